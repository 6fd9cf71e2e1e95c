"""The store: atomic commits, recovery after a kill, concurrent writers, readable tables."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ingest_cli, read_store_logs, snapshot

from terrainlog.errors import StoreError
from terrainlog.store import Store, hash_file


def _ingest_process(src: Path, store: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "terrainlog.cli",
            "ingest",
            str(src),
            "--profile",
            "husky-borealtc",
            "--store",
            str(store),
            "--no-progress",
            "--jobs",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def assert_consistent(root: Path) -> list[dict]:  # type: ignore[type-arg]
    """Every row's objects exist with the right bytes; every object belongs to a row."""
    store = Store.open(root)  # opening recovers what a killed writer left
    rows = read_store_logs(root)
    wanted = set()
    for row in rows:
        wanted.add(row["object_sha256"])
        wanted.update(f["sha256"] for f in row["source_files"])
    present = {p.parent.name + p.name for p in (root / "objects").rglob("*") if p.is_file()}
    assert present == wanted
    for sha in wanted:
        assert hash_file(store.objects.path_of(sha))[0] == sha
    assert list((root / "tmp").iterdir()) == []
    assert list((root / "journal").iterdir()) == []
    assert len({r["log_id"] for r in rows}) == len(rows)
    return rows


@pytest.mark.parametrize("delay", [0.4, 0.8, 1.2, 1.6, 2.0, 2.4])
def test_sigkill_mid_ingest_leaves_a_consistent_store(
    tmp_path: Path, sample_dir: Path, delay: float
) -> None:
    root = tmp_path / "store"
    proc = _ingest_process(sample_dir, root)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if not Store.exists(root):
        return  # killed before the store was created: nothing to leave behind
    rows = assert_consistent(root)
    assert len(rows) in (0, 6)  # the six sample logs land in one commit, or not at all
    assert ingest_cli(str(sample_dir), "--profile", "husky-borealtc", "--store", str(root)) == 0
    assert len(assert_consistent(root)) == 6


def _staged_object(store: Store, payload: bytes) -> tuple[Path, str]:
    import hashlib

    path = store.root / "tmp" / "orphan"
    path.write_bytes(payload)
    return path, hashlib.sha256(payload).hexdigest()


def test_recovery_rolls_back_a_commit_killed_before_its_rows(
    tmp_path: Path, sample_dir: Path
) -> None:
    root = tmp_path / "store"
    assert (
        ingest_cli(str(sample_dir / "ICE"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    store = Store.open(root)
    kept = snapshot(root / "objects")
    # What a writer killed between placing an object and appending its row leaves behind.
    staged, sha = _staged_object(store, b"half-committed normalised log")
    (root / "journal" / "dead.json").write_text(
        json.dumps({"log_ids": ["0123456789abcdef"], "placed": [sha]})
    )
    store.objects.place(staged, sha)
    assert store.objects.has(sha)
    Store.open(root)
    assert not store.objects.has(sha)
    assert snapshot(root / "objects") == kept
    assert not (root / "journal" / "dead.json").exists()
    assert_consistent(root)


def test_recovery_keeps_a_commit_whose_rows_landed(tmp_path: Path, sample_dir: Path) -> None:
    root = tmp_path / "store"
    assert (
        ingest_cli(str(sample_dir / "ICE"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    row = read_store_logs(root)[0]
    # Killed after the Delta commit, before the journal was removed.
    (root / "journal" / "late.json").write_text(
        json.dumps({"log_ids": [row["log_id"]], "placed": [row["object_sha256"]]})
    )
    Store.open(root)
    assert Store.open(root).objects.has(row["object_sha256"])
    assert_consistent(root)


def test_abandoned_staging_is_removed_but_live_staging_is_not(tmp_path: Path) -> None:
    store = Store.open(tmp_path / "store", create=True)
    dead = store.root / "tmp" / "dead"
    dead.mkdir()
    (dead / "partial.mcap").write_bytes(b"x" * 100)
    with store.staging() as live:
        (live / "work.mcap").write_bytes(b"y")
        Store.open(store.root)
        assert live.exists()
        assert not dead.exists()
    assert not live.exists()


def test_concurrent_ingests_of_the_same_logs_register_each_once(
    tmp_path: Path, sample_dir: Path
) -> None:
    root = tmp_path / "store"
    Store.open(root, create=True)
    procs = [_ingest_process(sample_dir, root) for _ in range(3)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0, 0]
    assert len(assert_consistent(root)) == 6


def test_not_a_store(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="not a terrainlog store"):
        Store.open(tmp_path)
    (tmp_path / "x").write_text("user file")
    with pytest.raises(StoreError, match="is not empty and is not a store"):
        Store.open(tmp_path, create=True)


def test_duckdb_and_polars_read_the_logs_table(tmp_path: Path, sample_dir: Path) -> None:
    import duckdb
    import polars as pl
    from deltalake import DeltaTable

    root = tmp_path / "store"
    assert ingest_cli(str(sample_dir), "--profile", "husky-borealtc", "--store", str(root)) == 0
    table = root / "tables" / "logs"
    frame = pl.read_delta(str(table))
    assert frame.height == 6
    counts = dict(frame.group_by("terrain").len().iter_rows())
    assert counts["ice"] == 1 and counts[None] == 1
    logs = DeltaTable(str(table)).to_pyarrow_dataset()  # noqa: F841 (DuckDB scans it by name)
    hours = duckdb.sql(
        "SELECT robot, sum(duration_s) / 3600 AS total_hours FROM logs GROUP BY robot"
    ).fetchall()
    assert hours[0][0] == "husky-a200"
    assert hours[0][1] == pytest.approx(sum(frame["duration_s"]) / 3600)
    assert (table / "_delta_log").is_dir()
