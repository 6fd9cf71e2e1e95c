"""The commit thread reads the tables' key columns once the first log is staged (beside the
reading of the next logs): not at all when nothing is new, and a key column that does not
read still fails the commit, naming its file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from terrainlog.ingest import discover, ingest
from terrainlog.profiles import load_profile
from terrainlog.store import Store, StoreDamageError
from terrainlog.store import tables as store_tables


def read_keys(store: Store) -> set[str]:
    """The tables of `store` whose key column this process holds (`Table.present`)."""
    return {
        Path(path).name
        for path, _c in store_tables._TABLE_INDEX
        if path.startswith(str(store.root))
    }


def run(store_root: Path, source: Path) -> list[str]:
    profile = load_profile("husky-borealtc")
    store = Store.open(store_root, create=True)
    return [o.status for o in ingest(store, discover([source], profile), profile)]


def renamed(sample: Path, target: Path, run_number: str) -> Path:
    """The sample's ICE run under a new run number: a new log."""
    folder = target / "ICE"
    folder.mkdir(parents=True)
    for kind in ("imu", "pro"):
        shutil.copyfile(sample / "ICE" / f"{kind}_11.csv", folder / f"{kind}_{run_number}.csv")
    return folder


def test_the_key_columns_are_read_only_when_a_log_is_staged(
    tmp_path: Path, sample_dir: Path
) -> None:
    root = tmp_path / "store"
    assert run(root, sample_dir / "ICE") == ["ingested"]
    store_tables._TABLE_INDEX.clear()
    assert run(root, sample_dir / "ICE") == ["unchanged"]
    # nothing new: only the stored logs' ids (what tells a log stored already) were read
    assert read_keys(Store.open(root)) == {"logs"}
    assert run(root, renamed(sample_dir, tmp_path / "more", "12")) == ["ingested"]
    assert read_keys(Store.open(root)) == {"logs", "segments", "labels"}
    assert len(Store.open(root).log_ids()) == 2


def test_a_key_column_that_does_not_read_fails_the_commit_naming_it(
    tmp_path: Path, sample_dir: Path
) -> None:
    root = tmp_path / "store"
    assert run(root, sample_dir / "ICE") == ["ingested"]
    (data,) = (root / "tables" / "segments").glob("*.parquet")
    data.write_bytes(b"x" * data.stat().st_size)  # the size its commit says, not parquet
    store_tables._TABLE_INDEX.clear()
    with pytest.raises(StoreDamageError, match="does not read as parquet") as caught:
        run(root, renamed(sample_dir, tmp_path / "more", "12"))
    assert caught.value.path == str(data)
    assert len(Store.open(root).log_ids()) == 1
