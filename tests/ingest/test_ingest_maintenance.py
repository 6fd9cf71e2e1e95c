"""An ingest compacts the tables it appended to once that is due, as a label commit does: a
store grown by ingests alone keeps few files per table."""

from __future__ import annotations

from pathlib import Path

import pytest

from terrainlog.ingest import discover, ingest
from terrainlog.ingest import run as ingest_run
from terrainlog.profiles import load_profile
from terrainlog.store import Store
from terrainlog.store.verify import verify


def live_files(store: Store, name: str) -> int:
    return len(getattr(store, name).delta().file_uris())


def ingest_one_log_a_commit(root: Path, sample_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Store:
    for name in ("FIRST_COMMIT", "COMMIT_EVERY", "COMMIT_AT_MOST"):
        monkeypatch.setattr(ingest_run, name, 1)
    profile = load_profile("husky-borealtc")
    store = Store.open(root, create=True)
    outcomes = ingest(store, discover([sample_dir], profile), profile)
    assert [o.status for o in outcomes] == ["ingested"] * 6
    return Store.open(root)


@pytest.mark.parametrize("compact_at", [4, 0])
def test_an_ingest_compacts_its_tables_once_due(
    tmp_path: Path, sample_dir: Path, monkeypatch: pytest.MonkeyPatch, compact_at: int
) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", str(compact_at))  # 0: never by itself
    plain = ingest_one_log_a_commit(tmp_path / "plain", sample_dir, monkeypatch)
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", "0")
    reference = ingest_one_log_a_commit(tmp_path / "reference", sample_dir, monkeypatch)
    for name in ("segments", "labels", "logs"):
        assert live_files(reference, name) == 6  # one commit, one file per log
        if compact_at:
            assert live_files(plain, name) < compact_at  # six small files made one
            operations = [c.get("operation") for c in getattr(plain, name).delta().history()]
            assert "OPTIMIZE" in operations
        else:
            assert live_files(plain, name) == 6
    assert verify(plain) == []
    assert (
        plain.segments_table()
        .sort_by("segment_id")
        .equals(reference.segments_table().sort_by("segment_id"))
    )
    assert plain.log_ids() == reference.log_ids()
    assert plain.labels.read().num_rows == reference.labels.read().num_rows
