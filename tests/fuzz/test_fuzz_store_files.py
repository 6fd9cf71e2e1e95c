"""Seeded fuzz of files planted in a store (issue 24): journal entries, head marks and seals,
claims, cache manifests and taxonomies, each mutated from a real one with hostile values
(absolute paths, `..`, other stores' tables, real ids, wrong types, deep nesting, junk
bytes). For every case: opening the store and `store verify` end in a result or one
TerrainlogError (never another exception), verify changes nothing, and no open changes a row
of any table or touches a file outside the store."""

from __future__ import annotations

import contextlib
import json
import random
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import snapshot
from store_helpers import ingest_into

from terrainlog.errors import TerrainlogError
from terrainlog.store import Store
from terrainlog.store.verify import verify_root

CASES = 48


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset

    root = tmp_path_factory.mktemp("fuzz-store") / "store"
    ingest_into(root, SAMPLE / "ICE")
    ingest_into(root, SAMPLE / "SNOW")
    create_dataset(Store.open(root), "w", DatasetSpec(kind="window", channels=("wheels",), folds=2))
    load_dataset(root, "w")  # columnar, index and arrays caches
    return root


def hostile_values(rng: random.Random, root: Path, victim: Path) -> list[Any]:
    store = Store.open(root)
    events = store.labels.read().column("event_id").to_pylist()
    shas = store.logs_table().column("object_sha256").to_pylist()
    return [
        str(victim),
        "xx" + str(victim),
        "../" * rng.randint(1, 6) + "etc/passwd",
        "tables/../../other/tables/labels",
        "tables/labels",
        "tables/logs",
        "tables/" + "a" * 300,
        "event_id",
        "1=1 OR event_id",
        "",
        None,
        0,
        -1,
        10**30,
        1.5,
        True,
        [],
        {},
        [[[[[[[]]]]]]],
        rng.choice(events),
        events[: rng.randint(1, len(events))],
        rng.choice(shas),
        shas,
        "\x00\n\u202e",
        "é" * 50,
        uuid.uuid4().hex,
    ]


def mutate(rng: random.Random, value: Any, pool: list[Any], depth: int = 0) -> Any:
    """`value` with some of its parts replaced by hostile ones."""
    if depth < 4 and isinstance(value, dict) and value:
        out = dict(value)
        for key in rng.sample(list(out), rng.randint(1, len(out))):
            out[key] = mutate(rng, out[key], pool, depth + 1)
        if rng.random() < 0.2:
            out.pop(rng.choice(list(out)), None)
        return out
    if depth < 4 and isinstance(value, list) and value and rng.random() < 0.6:
        out_list = list(value)
        at = rng.randrange(len(out_list))
        out_list[at] = mutate(rng, out_list[at], pool, depth + 1)
        return out_list
    return rng.choice(pool)


def journal_case(rng: random.Random, root: Path, pool: list[Any]) -> None:
    store = Store.open(root)
    events = store.labels.read().column("event_id").to_pylist()
    txn = uuid.uuid4().hex
    entry = {
        "format": 2,
        "txn": txn,
        "description": "planted",
        "placed": [rng.choice(store.logs_table().column("object_sha256").to_pylist())],
        "appends": [
            {"table": "tables/labels", "key": "event_id", "values": events[:5]},
            {"table": "tables/logs", "key": "log_id", "values": [uuid.uuid4().hex[:16]]},
        ],
    }
    if rng.random() < 0.1:
        entry = {"log_ids": rng.choice(pool), "placed": rng.choice(pool)}  # format 1
    text = json.dumps(mutate(rng, entry, pool))
    (root / "journal" / f"{txn}.json").write_text(text)


def head_case(rng: random.Random, root: Path, pool: list[Any]) -> None:
    table = root / "tables" / rng.choice(["logs", "segments", "labels"])
    name = rng.choice(["_terrainlog_head", "_terrainlog_seal"])
    current = (table / name).read_text()
    choice = rng.random()
    if choice < 0.4:
        data = json.dumps(mutate(rng, json.loads(current), pool)).encode()
    elif choice < 0.7:
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 40)))
    else:
        data = str(rng.choice([0, 1, 5, 99, -1, 10**25])).encode()
    (table / name).write_bytes(data)


def claims_case(rng: random.Random, root: Path, pool: list[Any]) -> None:
    folder = root / "ui" / "claims"
    folder.mkdir(parents=True, exist_ok=True)
    claim = {"segment_id": "s1", "holder": "h", "author": "a", "expires": 1e12}
    name = rng.choice(["s1.json", "x.json", "junk", ".lock"])
    if rng.random() < 0.5:
        (folder / name).write_text(json.dumps(mutate(rng, claim, pool)))
    else:
        (folder / name).write_bytes(bytes(rng.randrange(256) for _ in range(rng.randint(0, 64))))


def cache_case(rng: random.Random, root: Path, pool: list[Any]) -> None:
    manifest = rng.choice(sorted((root / "cache" / "columnar").glob("*/manifest.json")))
    data = json.loads(manifest.read_text())
    manifest.write_text(json.dumps(mutate(rng, data, pool)))


def taxonomy_case(rng: random.Random, root: Path, pool: list[Any]) -> None:
    from terrainlog.labels.taxonomy import BUILTIN_TAXONOMY

    text = bytearray(BUILTIN_TAXONOMY.read_bytes())
    for _ in range(rng.randint(1, 8)):
        at = rng.randrange(len(text))
        text[at : at + rng.randint(1, 8)] = rng.choice(
            [b"\xff\xfe", b"!!python/object:os.system ", b"&a [*a, *a]", b"{", b"\x00", b": :"]
        )
    (root / "taxonomy.yaml").write_bytes(bytes(text))


PLANTERS: list[Callable[[random.Random, Path, list[Any]], None]] = [
    journal_case,
    head_case,
    claims_case,
    cache_case,
    taxonomy_case,
]


def rows(root: Path) -> dict[str, list[Any]]:
    """Every table's rows, read by deltalake itself (not through the store's checks)."""
    from deltalake import DeltaTable

    out: dict[str, list[Any]] = {}
    for table in sorted((root / "tables").iterdir()):
        if (table / "_delta_log").is_dir():
            data = DeltaTable(str(table)).to_pyarrow_table(engine="datafusion")
            out[table.name] = sorted(map(str, data.to_pylist()))
    return out


@pytest.mark.parametrize("seed", range(CASES))
def test_a_planted_file_changes_nothing(template: Path, tmp_path: Path, seed: int) -> None:
    rng = random.Random(seed)
    root = tmp_path / "store"
    shutil.copytree(template, root)
    victim = tmp_path / "outside.txt"
    victim.write_text("outside the store")
    pool = hostile_values(rng, root, victim)
    before = rows(root)
    PLANTERS[seed % len(PLANTERS)](rng, root, pool)
    tables = snapshot(root / "tables")
    store, _faults = verify_root(root)  # never raises
    assert store is not None and snapshot(root / "tables") == tables  # verify is read-only
    with contextlib.suppress(TerrainlogError):  # else one clear error naming the file
        Store.open(root).logs_table()
    assert rows(root) == before
    assert victim.read_text() == "outside the store"
