"""`store verify` names every fault; `store log` tells how the tables grew."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import ingest_cli, read_store_logs

from terrainlog.cli import main
from terrainlog.store import Store
from terrainlog.store.verify import verify


@pytest.fixture
def root(tmp_path: Path, sample_dir: Path) -> Path:
    store = tmp_path / "store"
    assert (
        ingest_cli(
            str(sample_dir / "ICE"),
            str(sample_dir / "MIXED"),
            "--profile",
            "husky-borealtc",
            "--store",
            str(store),
        )
        == 0
    )
    return store


def test_a_fresh_store_verifies(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["store", "verify", "--store", str(root)]) == 0
    assert "0 faults (2 logs" in capsys.readouterr().out


def _object(root: Path, name: str) -> Path:
    row = next(r for r in read_store_logs(root) if r["name"] == name)
    return Store.open(root).objects.path_of(row["object_sha256"])


def test_a_missing_object(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _object(root, "ICE/11")
    path.chmod(0o644)
    path.unlink()
    assert main(["store", "verify", "--store", str(root)]) == 1
    assert "of log" in capsys.readouterr().err and "(ICE/11) is missing" in " ".join(
        verify(Store.open(root))
    )


def test_changed_bytes_and_a_damaged_normalised_file(root: Path) -> None:
    path = _object(root, "MIXED/00")
    path.chmod(0o644)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    problems = verify(Store.open(root))
    assert any("(MIXED/00): its bytes do not hash to its name" in p for p in problems)
    assert any("MIXED/00" in p and "damaged" in p for p in problems)
    assert not any("hash" in p for p in verify(Store.open(root), deep=False))


def test_orphans_and_leftovers(root: Path) -> None:
    store = Store.open(root)
    stray = store.objects.root / "ab" / ("c" * 62)
    stray.parent.mkdir(parents=True, exist_ok=True)
    stray.write_bytes(b"nobody's")
    (root / "journal" / "x.json").write_text("{}")
    problems = verify(store)
    assert any(p.code == "object-orphan" and "belongs to no log" in p for p in problems)
    assert any(p == "writer-leftover: journal/: left behind by a writer: x.json" for p in problems)
    assert any(p.code == "journal-corrupt" and p.path.endswith("x.json") for p in problems)


def test_segments_and_labels_pointing_nowhere(root: Path) -> None:
    store = Store.open(root)
    seg = store.segments.read().to_pylist()[0]
    store.segments.append([{**seg, "segment_id": "f" * 16, "end_index": 10**9}], "test")
    label = store.labels.read().to_pylist()[0]
    store.labels.append([{**label, "event_id": "e" * 16, "segment_id": "nowhere"}], "test")
    problems = verify(store)
    assert any(f"segment {'f' * 16} [" in p and "lies outside its log" in p for p in problems)
    assert any("labels: 1 events point at no segment" in p for p in problems)


def test_rollback_of_an_ingest_killed_between_its_segments_and_its_log_rows(
    tmp_path: Path, sample_dir: Path
) -> None:
    src = tmp_path / "store0"
    assert (
        ingest_cli(str(sample_dir / "SNOW"), "--profile", "husky-borealtc", "--store", str(src))
        == 0
    )
    snow = read_store_logs(src)[0]
    snow_segments = Store.open(src).segments.read()
    root = tmp_path / "store"
    assert (
        ingest_cli(str(sample_dir / "ICE"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    store = Store.open(root)
    # The state a writer leaves when killed after appending SNOW's segments (and their source
    # labels) but before its log row: its journal is still there.
    tx = store.transaction("killed ingest")
    store._plan_segments(tx, snow_segments)  # the segments, then their source labels
    for step in tx.appends:
        step.table.append(step.rows, "killed ingest")
    (root / "journal" / "dead.json").write_text(
        json.dumps({"log_ids": [snow["log_id"]], "placed": []})
    )
    assert verify(store)  # segments of a log that is not there
    Store.open(root)
    assert verify(Store.open(root)) == []
    assert (
        ingest_cli(str(sample_dir / "SNOW"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    assert verify(Store.open(root)) == []
    assert len(read_store_logs(root)) == 2


def test_store_log_lists_every_table_version(
    root: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        ingest_cli(str(sample_dir / "SNOW"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    capsys.readouterr()
    assert main(["store", "log", "--store", str(root), "--json"]) == 0
    changes = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    logs = [c for c in changes if c["table"] == "logs"]
    assert [c["version"] for c in logs] == [0, 1]
    assert [c["rows_added"] for c in logs] == [2, 1]
    assert logs[1]["description"] == "ingest 1 logs"
    assert {c["table"] for c in changes} == {"logs", "segments", "labels"}


def test_verify_on_a_copy_elsewhere(root: Path, tmp_path: Path) -> None:
    copy = tmp_path / "moved"
    shutil.copytree(root, copy)
    assert verify(Store.open(copy)) == []
