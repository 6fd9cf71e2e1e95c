"""The key index that `Table.present` answers from (store/keyindex.py): kept in the store's
cache so that a new process reads only the data files added since it was written, the same
answer as a full read, and never believed when it is damaged or names a file that is no
longer live (a compaction, a delete)."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest
from deltalake import DeltaTable, write_deltalake

from terrainlog.store import Store, Table, keyindex
from terrainlog.store import tables as store_tables

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])


def hexid(n: int) -> str:
    return f"{n * 0x9E3779B97F4A7C15 % 2**64:016x}"


ASKED = [hexid(n) for n in range(40)] + ["note a", "NOTE", hexid(7).upper(), "ffffffffffffffff"]


def held(path: Path) -> set[str]:
    """The ids of ASKED that a full read of the table finds."""
    stored = DeltaTable(str(path)).to_pyarrow_table(columns=["note_id"], engine="datafusion")
    return set(ASKED) & {str(v) for v in stored.column("note_id").to_pylist()}


def new_process(table: Table) -> Table:
    """The table as a new process sees it: no key index made in this one, a new handle."""
    store_tables._TABLE_INDEX.clear()
    store_tables._TABLE_KEYS.clear()
    return Table(table.path, NOTES)


@pytest.fixture
def notes(tmp_path: Path) -> tuple[Table, Path]:
    """A table of a folder store, `SAVE_AFTER + 2` data files of one id each, and `note a`."""
    store = Store.open(tmp_path / "store", create=True)
    table = Table(store.root / "tables" / "notes", NOTES)
    for n in range(keyindex.SAVE_AFTER + 2):
        table.append([{"note_id": hexid(n), "text": "x"}], f"note {n}")
    table.append([{"note_id": "note a", "text": "not hex"}], "note a")
    return table, store.root / "cache" / "keys" / "notes" / "note_id.idx"


def reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The data files `present` reads from here on (the real reader, counted)."""
    seen: list[str] = []
    real = store_tables._file_column

    def counted(path: Path, column: str) -> pa.Array:
        seen.append(Path(path).name)
        return real(path, column)

    monkeypatch.setattr(store_tables, "_file_column", counted)
    return seen


def test_a_new_process_reads_only_the_files_added_since_the_index(
    notes: tuple[Table, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    table, index = notes
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert index.is_file()  # more than SAVE_AFTER files read: written
    table.append([{"note_id": hexid(30), "text": "y"}], "one more")
    seen = reads(monkeypatch)
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert len(seen) == 1  # the index, and the one file added since
    assert {hexid(30), "note a"} <= table.present("note_id", ASKED)
    assert hexid(7).upper() not in table.present("note_id", ASKED)  # ids are exact strings


def test_a_damaged_index_is_not_believed_and_is_written_again(
    notes: tuple[Table, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    table, index = notes
    new_process(table).present("note_id", ["x"])
    data = bytearray(index.read_bytes())
    data[-3] ^= 0xFF  # an id changed, its digest not
    index.write_bytes(bytes(data))
    seen = reads(monkeypatch)
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert len(seen) == len(DeltaTable(str(table.path)).file_uris())  # read whole again
    assert keyindex.load_index(table.path, "note_id") is not None  # and written again
    index.write_bytes(b"not an index")
    assert new_process(table).present("note_id", ASKED) == held(table.path)


def test_an_index_naming_a_file_no_longer_live_is_not_believed(
    notes: tuple[Table, Path],
) -> None:
    table, index = notes
    new_process(table).present("note_id", ["x"])
    before = index.read_bytes()
    DeltaTable(str(table.path)).optimize.compact()  # every file replaced by one
    table.delete("note_id", [hexid(3)], "drop one")
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert hexid(3) not in table.present("note_id", ASKED)
    assert index.read_bytes() == before  # one file now: nothing written, nothing believed


def test_a_table_outside_a_store_keeps_no_index(tmp_path: Path) -> None:
    table = Table(tmp_path / "notes", NOTES)
    for n in range(keyindex.SAVE_AFTER + 1):
        table.append([{"note_id": hexid(n), "text": "x"}], f"note {n}")
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert keyindex.index_path(table.path, "note_id") is None
    assert not list(tmp_path.rglob("*.idx"))


def test_a_commit_s_own_rows_are_not_read_back_another_writer_s_are(
    notes: tuple[Table, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    table, _index = notes
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    seen = reads(monkeypatch)
    table.append([{"note_id": hexid(31), "text": "mine"}], "mine")
    assert table.present("note_id", ASKED) == held(table.path)
    assert seen == []  # this Table wrote that file: its ids were taken as it wrote them
    theirs = pa.Table.from_pylist([{"note_id": hexid(32), "text": "theirs"}], schema=NOTES)
    write_deltalake(str(table.path), theirs, mode="append")  # another process's commit
    table.append([{"note_id": hexid(33), "text": "mine"}], "mine again")
    assert table.present("note_id", ASKED) == held(table.path)
    assert len(seen) == 2  # the other writer's file and the one after it: read
    fresh = Table(tmp := table.path.parent / "fresh", NOTES)
    fresh.append([{"note_id": hexid(34), "text": "first"}], "made")
    assert fresh.present("note_id", ASKED) == held(tmp) == {hexid(34)}
    assert len(seen) == 2


def test_a_table_of_few_large_files_keeps_its_index_by_its_ids(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As after a compaction: one data file, SAVE_IDS ids, written once read."""
    store = Store.open(tmp_path / "store", create=True)
    table = Table(store.root / "tables" / "notes", NOTES)
    rows = [{"note_id": hexid(n), "text": None} for n in range(keyindex.SAVE_IDS)]
    table.append(rows, "many")
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    seen = reads(monkeypatch)
    assert new_process(table).present("note_id", ASKED) == held(table.path)
    assert seen == []  # from the index written by the process before
