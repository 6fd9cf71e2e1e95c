"""What an ingest knows of the logs stored when it starts (`run.StoredLogs`): which ids are
there, from the logs table's key index, and their terrains, read only when a log turns out
to be stored already; a log stored under another terrain still says so."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

from terrainlog.ingest import discover, ingest
from terrainlog.ingest.run import StoredLogs
from terrainlog.profiles import load_profile
from terrainlog.store import Store


def copy_run(sample: Path, target: Path, terrain: str, run_number: str) -> Path:
    """The sample's ICE/11 run under `terrain` and `run_number` (the same bytes and names
    as ICE/11 where `run_number` is 11: the same log)."""
    folder = target / terrain
    folder.mkdir(parents=True)
    for kind in ("imu", "pro"):
        shutil.copyfile(sample / "ICE" / f"{kind}_11.csv", folder / f"{kind}_{run_number}.csv")
    return folder


def test_stored_ids_come_from_the_index_and_terrains_only_when_one_is_found(
    tmp_path: Path, sample_dir: Path
) -> None:
    profile = load_profile("husky-borealtc")
    store = Store.open(tmp_path / "store", create=True)
    assert [o.status for o in ingest(store, discover([sample_dir / "ICE"], profile), profile)]
    stored = {r["log_id"]: r["terrain"] for r in store.logs.read().to_pylist()}

    known = StoredLogs(Store.open(store.root))
    assert "0123456789abcdef" not in known and "not an id" not in known and 7 not in known
    assert known._terrains is None  # nothing stored asked about: the table was not read
    (log_id,) = stored
    assert log_id in known and known[log_id] == stored[log_id] == "ice"
    assert dict(known) == stored
    worker = pickle.loads(pickle.dumps(known))  # what a worker process gets: the ids alone
    assert log_id in worker and "0123456789abcdef" not in worker and 7 not in worker
    assert not isinstance(worker, StoredLogs)  # no table to read in a forked worker

    again = discover([copy_run(sample_dir, tmp_path / "again", "SNOW", "11")], profile)
    (outcome,) = ingest(Store.open(store.root), again, profile)
    assert outcome.status == "unchanged" and outcome.log_id == log_id
    (warning,) = outcome.warnings
    assert f"the same files as stored log {log_id} (terrain ice)" in warning
    assert "the terrain snow they carry here is not recorded" in warning


def test_worker_processes_report_a_stored_log_under_another_terrain(
    tmp_path: Path, sample_dir: Path
) -> None:
    profile = load_profile("husky-borealtc")
    store = Store.open(tmp_path / "store", create=True)
    ingest(store, discover([sample_dir / "ICE"], profile), profile)
    (log_id,) = store.logs.read(columns=["log_id"]).column("log_id").to_pylist()
    again = [
        copy_run(sample_dir, tmp_path / "again", "SNOW", "11"),  # ICE/11's bytes as snow
        copy_run(sample_dir, tmp_path / "new", "GRASS", "12"),  # a new log (another name)
    ]
    outcomes = ingest(Store.open(store.root), discover(again, profile), profile, jobs=2)
    by_status = {o.status: o for o in outcomes}
    assert set(by_status) == {"unchanged", "ingested"}
    stored = by_status["unchanged"]
    assert stored.log_id == log_id
    (warning,) = stored.warnings  # the terrain read by this process, not by the worker
    assert f"the same files as stored log {log_id} (terrain ice)" in warning
    assert "the terrain snow they carry here is not recorded" in warning
