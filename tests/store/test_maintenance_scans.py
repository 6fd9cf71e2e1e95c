"""The damage checks that find commits by name instead of listing the log: on a table with a
checkpoint (as maintenance leaves it) a lost, garbled or missing newest commit is still named,
a Table's incremental check within one process sees damage done after it looked, and label
appends never list a `_delta_log` folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow as pa
import pytest
from conftest import SAMPLE, ingest_cli

from terrainlog.labels import LabelEvent, append_events
from terrainlog.store import Store, StoreDamageError, Table
from terrainlog.store.damage import last_checkpoint, scan_table
from terrainlog.store.maintenance import optimize_table

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False)])


@pytest.fixture
def checkpointed(tmp_path: Path) -> Table:
    """A table of 6 commits, compacted and checkpointed at 7, then 3 more commits."""
    store = Store.open(tmp_path / "store", create=True)
    table = Table(tmp_path / "store" / "tables" / "notes", NOTES)
    for i in range(6):
        table.append([{"note_id": f"a{i}"}], "note")
    optimize_table(store, table, retention_hours=0)
    for i in range(3):
        table.append([{"note_id": f"b{i}"}], "note")
    return table


def commit(table: Table, version: int) -> Path:
    path = Path(str(table.path)) / "_delta_log" / f"{version:020d}.json"
    assert path.is_file()
    return path


def codes(table: Table) -> list[str]:
    return [f.code for f in scan_table(table.path).faults]


def test_the_probed_scan_is_the_listed_one(checkpointed: Table) -> None:
    base = last_checkpoint(checkpointed.path)
    assert base is not None and base < checkpointed.version()  # type: ignore[operator]
    cheap, deep = scan_table(checkpointed.path), scan_table(checkpointed.path, deep=True)
    assert cheap.faults == deep.faults == []
    assert cheap.newest == deep.newest and cheap.live == deep.live


def test_a_lost_commit_after_the_checkpoint_is_named(checkpointed: Table) -> None:
    newest = checkpointed.version()
    assert newest is not None
    commit(checkpointed, newest - 1).unlink()  # in the middle: the probe stops short
    assert codes(checkpointed) == ["table-commit-missing"]


def test_a_lost_newest_commit_is_named(checkpointed: Table) -> None:
    newest = checkpointed.version()
    assert newest is not None
    commit(checkpointed, newest).unlink()
    assert "table-commit-missing" in codes(checkpointed)


def test_a_garbled_commit_after_the_checkpoint_is_named(checkpointed: Table) -> None:
    newest = checkpointed.version()
    assert newest is not None
    commit(checkpointed, newest - 1).write_text("")
    assert "table-commit-corrupt" in codes(checkpointed)


def test_the_incremental_check_of_one_table_sees_later_damage(checkpointed: Table) -> None:
    assert checkpointed.keys("note_id") >= {"a0", "b2"}  # its scan is kept now
    newest = checkpointed.version()
    assert newest is not None
    commit(checkpointed, newest).unlink()  # the head mark still says newest
    with pytest.raises(StoreDamageError, match="table-commit-missing"):
        checkpointed.append([{"note_id": "c0"}], "note")


def test_label_appends_never_list_a_log_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    store = Store.open(root)
    ids = sorted(store.segments.keys("segment_id"))
    append_events(store, [LabelEvent(ids[0], "ice", "ann")])  # the first: caches made
    listed: list[str] = []
    real = Path.iterdir

    def iterdir(self: Path):  # type: ignore[no-untyped-def]
        if self.name == "_delta_log":
            listed.append(str(self))
        return real(self)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    for i in range(1, 40):
        append_events(store, [LabelEvent(ids[i], "snow", "ann")])
    assert listed == []
    assert len(store.labels.read()) == 959 + 40
    shutil.rmtree(root / "cache", ignore_errors=True)
