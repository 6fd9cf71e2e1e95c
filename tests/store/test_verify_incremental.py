"""`store verify --since-last`: only what was added since the last clean verify is checked;
a record that does not match the store is not believed."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from conftest import ingest_cli, read_store_logs

from terrainlog.cli import main
from terrainlog.labels import LabelEvent, append_events
from terrainlog.store import Store, verify_state
from terrainlog.store.verify_state import STATE, verify_since_last


def _ingest(store: Path, *runs: Path) -> None:
    args = [str(r) for r in runs]
    assert ingest_cli(*args, "--profile", "husky-borealtc", "--store", str(store)) == 0


@pytest.fixture
def root(tmp_path: Path, sample_dir: Path) -> Path:
    store = tmp_path / "store"
    _ingest(store, sample_dir / "ICE")
    return store


def _verify(root: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, Any]:
    capsys.readouterr()  # what ingests printed before
    code = main(["store", "verify", "--json", "--no-progress", "--store", str(root), *extra])
    return code, json.loads(capsys.readouterr().out)


def _label(root: Path, count: int) -> None:
    store = Store.open(root)
    ids = sorted(store.segment_ids())
    for i in range(count):
        append_events(store, [LabelEvent(ids[i % len(ids)], "ice", "ann")])


def _flip(path: Path) -> None:
    path.chmod(0o644)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _object(root: Path, name: str) -> Path:
    row = next(r for r in read_store_logs(root) if r["name"] == name)
    return Path(str(Store.open(root).objects.path_of(row["object_sha256"])))


def test_new_appends_are_checked_and_a_fault_in_them_named(
    root: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, first = _verify(root, capsys)
    assert code == 0 and first["faults"] == [] and "check" not in first  # shape as before
    assert (root / STATE).is_file()
    _label(root, 2)
    code, clean = _verify(root, capsys, "--since-last")
    assert code == 0 and clean["check"]["mode"] == "incremental", clean
    _label(root, 2)  # new since that clean run (which moved the record on)
    _ingest(root, sample_dir / "MIXED")
    sha = next(r for r in read_store_logs(root) if r["name"] == "MIXED/00")["object_sha256"]
    # faults in the new parts: the new log's object, the newest label file
    _flip(_object(root, "MIXED/00"))
    newest = max((root / "tables" / "labels").glob("*.parquet"), key=lambda p: p.stat().st_mtime)
    newest.write_bytes(newest.read_bytes()[:-10])
    code, found = _verify(root, capsys, "--since-last")
    assert code == 1 and found["check"]["mode"] == "incremental"
    codes = {(f["code"], Path(f["path"]).name) for f in found["faults"]}
    assert ("table-file-corrupt", newest.name) in codes
    assert any(f["code"] == "object-corrupt" and sha[:16] in f["message"] for f in found["faults"])


def _write_state(root: Path, edit: Any, *, redigest: bool) -> None:
    path = root / STATE
    raw = json.loads(path.read_text())
    edit(raw)
    if redigest:
        body = {k: raw[k] for k in ("format", "tables", "objects")}
        raw["digest"] = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    path.write_text(json.dumps(raw))


def test_a_tampered_or_forged_record_is_not_believed(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _verify(root, capsys)[0] == 0
    saved = (root / STATE).read_text()
    _flip(_object(root, "ICE/11"))  # damage to a part verified before
    code, quiet = _verify(root, capsys, "--since-last")
    assert code == 0 and quiet["check"]["mode"] == "incremental"  # not re-found (documented)

    def ahead(raw: Any) -> None:
        raw["tables"]["logs"]["version"] += 5  # a version the table never reached

    def other_commit(raw: Any) -> None:
        raw["tables"]["logs"]["commit_sha256"] = "0" * 64

    forgeries = [
        (lambda raw: raw["objects"].append("f" * 64), False),  # edited, digest not redone
        (other_commit, True),  # forged: not the commit that was verified
        (ahead, True),
        (lambda raw: raw.update(tables=[]), True),  # not of the form
    ]
    for edit, redigest in forgeries:
        (root / STATE).write_text(saved)
        _write_state(root, edit, redigest=redigest)
        code, found = _verify(root, capsys, "--since-last")
        assert code == 1 and found["check"]["mode"] == "full", found["check"]
        assert "not believed" in found["check"]["note"]
        assert {f["code"] for f in found["faults"]} == {"object-corrupt"}, found["faults"]
    (root / STATE).write_text("{not json")
    assert _verify(root, capsys, "--since-last")[1]["check"]["mode"] == "full"


def test_only_the_new_parts_are_read(
    root: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: Any
) -> None:
    assert _verify(root, capsys)[0] == 0
    old_files = {str(p) for p in root.glob("tables/*/*.parquet")}
    old_objects = {p.parent.name + p.name for p in (root / "objects").rglob("*") if p.is_file()}
    _label(root, 3)
    hashed: list[Path] = []
    real = verify_state.hash_file

    def counting(path: Path) -> Any:
        hashed.append(path)
        return real(path)

    opened: list[str] = []

    class Counting(pq.ParquetFile):  # the real reader, counting what it opens
        def __init__(self, source: Any, *args: Any, **kwargs: Any) -> None:
            opened.append(str(source))
            super().__init__(source, *args, **kwargs)

    monkeypatch.setattr(verify_state, "hash_file", counting)
    monkeypatch.setattr(pq, "ParquetFile", Counting)
    done = verify_since_last(Store(root))
    assert done.mode == "incremental" and done.faults == []
    labels = [f for f in done.files_read if "/labels/" in f]
    assert len(labels) == len(done.files_read) == 3  # one data file per new label commit
    assert not set(done.files_read) & old_files
    assert opened and set(opened) <= set(done.files_read), opened  # no old data file opened
    assert hashed == [] and done.objects_hashed == []
    _ingest(root, sample_dir / "MIXED")
    opened.clear()
    done = verify_since_last(Store(root))
    assert done.mode == "incremental" and done.faults == []
    assert done.objects_hashed and not set(done.objects_hashed) & old_objects
    assert len(hashed) == len(done.objects_hashed)
    assert not set(done.files_read) & old_files
    assert set(opened) <= set(done.files_read), opened


def test_the_record_outlives_the_expiry_of_the_commits_it_names(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.store.maintenance import optimize_store

    assert _verify(root, capsys)[0] == 0
    _label(root, 5)
    optimize_store(Store.open(root), retention_hours=0)  # compacts, vacuums, expires the log
    assert not (root / "tables" / "labels" / "_delta_log" / f"{0:020d}.json").exists()
    _label(root, 2)
    done = verify_since_last(Store(root))
    assert done.mode == "incremental" and done.faults == [], done.note
    labels = [f for f in done.files_read if "/labels/" in f]
    assert len(labels) == 3  # the compacted file and the two new ones, nothing older
    code, clean = _verify(root, capsys, "--since-last")
    assert code == 0 and clean["check"]["mode"] == "incremental"
    assert clean["rows"]["labels"] == len(Store.open(root).labels.read())  # from statistics
