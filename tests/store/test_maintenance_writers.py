"""Maintenance beside other writers, and on an S3 store served by moto: label writers in
other processes (each compacting by itself past a low threshold) and `store optimize` runs
at the same time lose no event and double none; a bucket store compacts, vacuums and still
loads its pinned dataset version the same."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
from conftest import SAMPLE, ingest_cli, new_bucket

from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.errors import StoreError
from terrainlog.labels import LabelEvent, append_events, current_labels, read_events
from terrainlog.store import Store
from terrainlog.store.damage import scan_table
from terrainlog.store.maintenance import optimize_store
from terrainlog.store.verify import verify

WRITER = Path(__file__).parents[1] / "labels" / "label_writer.py"


def human_events(store: Store) -> list[dict[str, object]]:
    events = read_events(store)
    return events.filter(pc.equal(events.column("origin"), "human")).to_pylist()


def test_writers_and_optimize_at_once_lose_nothing(tmp_path: Path) -> None:
    root = tmp_path / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    env = {**os.environ, "TERRAINLOG_COMPACT_AT": "8"}  # the writers compact by themselves
    count, names = 40, ["w0", "w1"]
    procs = [
        subprocess.Popen(
            [sys.executable, str(WRITER), str(root), name, str(count)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for name in names
    ]
    for proc in procs:
        assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()
    runs = 0
    while any(proc.poll() is None for proc in procs) or runs == 0:
        optimize_store(Store.open(root))  # the default retention: nothing young is removed
        runs += 1
    outputs = [proc.communicate(timeout=120)[0] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0]
    reported = {line.split()[1] for out in outputs for line in out.splitlines()}
    store = Store.open(root)
    stored = Counter(str(e["event_id"]) for e in human_events(store))
    assert len(reported) == len(names) * count
    assert set(stored) == reported and max(stored.values()) == 1
    assert len(scan_table(store.labels.path).live) < len(names) * count  # compacted meanwhile
    assert verify(store, deep=True) == []


def test_maintenance_on_an_s3_store(moto_endpoint: str, monkeypatch: pytest.MonkeyPatch) -> None:
    uri = f"s3://{new_bucket(moto_endpoint)}/lab/store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", uri) == 0
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "16")
    store = Store.open(uri)
    ids = sorted(r["segment_id"] for r in store.segments_table().to_pylist())
    create_dataset(store, "pinned", DatasetSpec(kind="window"))
    before = load_dataset(Store.open(uri), "pinned@1")
    at_zero = store.labels.read(version=0)
    for i in range(40):
        append_events(store, [LabelEvent(ids[(5 * i) % len(ids)], "ice", "ann")])
    assert len(scan_table(store.labels.path).live) <= 17  # compacted by the appends on S3
    view = current_labels(store).to_pylist()
    done = {r.table: r for r in optimize_store(Store.open(uri), retention_hours=0)}
    assert done["tables/labels"].files_removed > 0 and done["tables/labels"].pinned == [0]
    fresh = Store.open(uri)
    after = load_dataset(fresh, "pinned@1")
    assert list(after.labels) == list(before.labels)
    assert np.array_equal(after.X, before.X, equal_nan=True)
    assert current_labels(fresh).to_pylist() == view
    assert verify(fresh, deep=False) == []
    # The log before the newest checkpoint expired on S3 too; the pinned version reads from
    # its own checkpoint, an unpinned old one is a clear error.
    names = {p.name for p in (fresh.labels.path / "_delta_log").iterdir()}
    assert done["tables/labels"].log_files_removed > 30
    assert f"{0:020d}.checkpoint.parquet" in names and f"{1:020d}.json" not in names
    assert fresh.labels.read(version=0) == at_zero
    with pytest.raises(StoreError, match="version 1 is no longer kept"):
        fresh.labels.read(version=1)
