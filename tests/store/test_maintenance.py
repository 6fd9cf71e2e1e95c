"""Table maintenance on a real store: compaction, checkpoints and vacuum through Delta Lake's
own operations keep every pinned dataset version and the labels' current view as they were,
bound the labels table's files under a day of single-event commits, and leave nothing for
`store verify` to find."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from conftest import SAMPLE, ingest_cli

from terrainlog.cli import main
from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.errors import StoreError
from terrainlog.labels import LabelEvent, append_events, current_labels
from terrainlog.store import Store
from terrainlog.store.damage import scan_table
from terrainlog.store.expiry import read_expired
from terrainlog.store.keyindex import load_index
from terrainlog.store.maintenance import (
    MIN_RETENTION_HOURS,
    Settings,
    optimize_store,
    optimize_table,
    pinned_versions,
)
from terrainlog.store.verify import verify


@pytest.fixture
def root(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    template = tmp_path_factory.getbasetemp() / "maintenance-sample-store"
    if not template.exists():
        building = tmp_path_factory.mktemp("building") / "store"
        assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(building)) == 0
        building.rename(template)
    shutil.copytree(template, tmp_path / "store")
    return tmp_path / "store"


def window_ids(store: Store) -> list[str]:
    rows = store.segments_table().to_pylist()
    return sorted(r["segment_id"] for r in rows if r["kind"] == "window")


def live_files(store: Store) -> int:
    return len(scan_table(store.labels.path).live)


def disk_files(store: Store) -> int:
    return len(list(store.labels.path.glob("*.parquet")))


def log_files(store: Store) -> list[str]:
    return sorted(p.name for p in (store.labels.path / "_delta_log").iterdir())


def single_appends(store: Store, ids: list[str], count: int, labels: tuple[str, ...]) -> None:
    for i in range(count):
        event = LabelEvent(ids[(7 * i) % len(ids)], labels[i % len(labels)], f"user{i % 3}")
        append_events(store, [event])


def sorted_current(store: Store) -> list[dict[str, object]]:
    rows = current_labels(store).to_pylist()
    return sorted(rows, key=lambda r: str(r["segment_id"]))


def test_a_pinned_version_loads_the_same_arrays_after_compaction_and_vacuum(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "0")  # only the explicit run below
    store = Store.open(root)
    ids = window_ids(store)
    single_appends(store, ids, 30, ("ice", "snow"))
    create_dataset(store, "pinned", DatasetSpec(kind="window"))
    before = load_dataset(Store.open(root), "pinned@1")
    single_appends(store, ids, 120, ("asphalt", "flooring", "snow"))
    view = sorted_current(store)
    files = disk_files(store)
    assert live_files(store) > 120

    done = {r.table: r for r in optimize_store(Store.open(root), retention_hours=0)}
    labels = done["tables/labels"]
    assert labels.files_compacted > 120 and labels.files_after <= 2
    assert labels.files_removed > 0 and labels.pinned  # the version the dataset read is kept
    assert disk_files(store) < files

    # The log before the newest checkpoint expired, but the pinned version's checkpoint.
    log = root / "tables" / "labels" / "_delta_log"
    pin = pinned_versions(Store.open(root))["labels"]
    assert len(pin) == 1 and (log / f"{min(pin):020d}.checkpoint.parquet").is_file()
    assert not (log / f"{0:020d}.json").exists() and labels.log_files_removed > 120
    assert len(log_files(store)) <= 8, log_files(store)
    expired = read_expired(store.labels.path)
    assert expired is not None and expired.pinned == frozenset(pin)
    unpinned = min(pin) + 1
    with pytest.raises(StoreError, match=f"version {unpinned} is no longer kept"):
        Store.open(root).labels.read(version=unpinned)

    for cache in (root / "cache" / "datasets").glob("*"):
        cache.unlink()  # a cold load: the tables read again at the pinned versions
    fresh = Store.open(root)
    after = load_dataset(fresh, "pinned@1")
    assert list(after.labels) == list(before.labels)
    assert np.array_equal(after.X, before.X, equal_nan=True)
    assert sorted_current(fresh) == view
    assert verify(fresh, deep=True) == []
    append_events(store, [LabelEvent(ids[0], "ice", "ann")])  # a handle from before expiry
    assert Store.open(root).labels.row_count() == len(Store.open(root).labels.read())
    (log / f"{min(pin):020d}.checkpoint.parquet").unlink()  # a pinned version lost
    codes = {f.code for f in verify(Store.open(root), deep=True)}
    assert "table-checkpoint-corrupt" in codes


def test_a_day_of_single_commits_leaves_a_bounded_labels_table(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "64")
    store = Store.open(root)
    ids = window_ids(store)
    single_appends(store, ids, 600, ("asphalt", "snow", "ice", "flooring"))
    view = sorted_current(store)
    assert live_files(store) <= 65  # compacted whenever 64 small files had gathered
    assert len(store.labels.read()) == 959 + 600  # the source labels and every event
    assert len(log_files(store)) > 600  # one commit file each, and checkpoints
    # Files compacted away stay for the retention (time travel), then vacuum removes them,
    # and the commits before the newest checkpoint expire (nothing is pinned).
    optimize_store(Store.open(root), retention_hours=0)
    fresh = Store.open(root)
    assert disk_files(fresh) <= 3 and live_files(fresh) <= 2
    assert len(log_files(fresh)) <= 5, log_files(fresh)  # checkpoint, vacuum commits
    assert sorted_current(fresh) == view
    assert verify(fresh, deep=True) == []


def test_store_optimize_json_and_the_journal(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store.open(root)
    single_appends(store, window_ids(store), 5, ("ice",))
    assert main(["store", "optimize", "--json", "--store", str(root)]) == 0
    rows = json.loads(capsys.readouterr().out)["tables"]  # one document (docs/cli.md)
    by_table = {r["table"]: r for r in rows}
    assert {"tables/labels", "tables/logs", "tables/segments"} <= set(by_table)
    assert by_table["tables/labels"]["files_compacted"] == 6
    assert by_table["tables/labels"]["files_after"] == 1
    assert not list((root / "journal").glob("*.json"))  # the run's entry is gone
    assert main(["store", "optimize", "--store", str(root)]) == 0
    assert "tables/labels" in capsys.readouterr().out
    optimize_store(Store.open(root), retention_hours=0)  # the compacted files go
    again = optimize_store(Store.open(root), retention_hours=0)  # nothing left to do
    assert all(r.version_after == r.version_before for r in again)  # not even a commit


def test_pinned_versions_come_from_every_version_column(root: Path) -> None:
    store = Store.open(root)
    create_dataset(store, "a", DatasetSpec(kind="window"))
    single_appends(store, window_ids(store), 3, ("ice",))
    create_dataset(store, "a", DatasetSpec(kind="window"))
    pins = pinned_versions(Store.open(root))
    assert pins["labels"] == {0, 3} and pins["logs"] == {0} and pins["segments"] == {0}


def test_settings_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "10")
    monkeypatch.setenv("TERRAINLOG_RETENTION_HOURS", "0")  # raised to the floor
    settings = Settings.from_env()
    assert settings.compact_at == 10 and settings.retention_hours == MIN_RETENTION_HOURS
    monkeypatch.setenv("TERRAINLOG_RETENTION_HOURS", "0.5")  # fractions of an hour
    assert Settings.from_env().retention_hours == 0.5
    monkeypatch.delenv("TERRAINLOG_RETENTION_HOURS")
    assert Settings.from_env().retention_hours == 0.25  # the default: 15 minutes
    monkeypatch.setenv("TERRAINLOG_SMALL_FILE_MB", "lots")
    with pytest.raises(Exception, match=r"TERRAINLOG_SMALL_FILE_MB: 'lots' is not a number"):
        Settings.from_env()


def test_maintenance_of_a_table_another_module_owns(root: Path) -> None:
    from terrainlog.store import Table

    notes = Table(root / "tables" / "notes", pa.schema([pa.field("note_id", pa.string())]))
    for i in range(4):
        notes.append([{"note_id": f"n{i}"}], "note")
    done = {r.table: r for r in optimize_store(Store.open(root), retention_hours=0)}
    assert done["tables/notes"].files_after == 1
    assert notes.keys("note_id") == {"n0", "n1", "n2", "n3"}
    assert verify(Store.open(root), deep=True) == []


def test_a_compaction_leaves_a_key_index_of_the_compacted_files(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "0")  # only the explicit run below
    store = Store.open(root)
    single_appends(store, window_ids(store), 20, ("ice", "snow"))
    done = optimize_table(store, store.labels, retention_hours=0)
    assert done.files_compacted > 20
    fresh = Store.open(root)
    live = frozenset(fresh.labels.scan().live)
    index = load_index(fresh.labels.path, "event_id")  # what the next writer loads
    assert index is not None and index.files == live  # not the files compacted away
    every = set(fresh.labels.read(columns=["event_id"]).column("event_id").to_pylist())
    assert index.present(every | {"0" * 16}) == every
