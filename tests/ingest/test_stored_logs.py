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
    assert pickle.loads(pickle.dumps(known)) == stored  # what a worker process gets

    again = discover([copy_run(sample_dir, tmp_path / "again", "SNOW", "11")], profile)
    (outcome,) = ingest(Store.open(store.root), again, profile)
    assert outcome.status == "unchanged" and outcome.log_id == log_id
    (warning,) = outcome.warnings
    assert f"the same files as stored log {log_id} (terrain ice)" in warning
    assert "the terrain snow they carry here is not recorded" in warning
