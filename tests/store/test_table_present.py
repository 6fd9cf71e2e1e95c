"""`Table.present`: which of some ids a table holds, from its key column kept in Arrow, the
same answer as a full read as the table is appended to, deleted from, written by others,
compacted and made again; a data file that does not read is named."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow as pa
import pytest
from deltalake import DeltaTable, write_deltalake

from terrainlog.store import StoreDamageError, Table

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])
ASKED = ["a", "b", "c", "d", "e", "f", "zz", "note a"]


def notes(*ids: str) -> list[dict[str, str | None]]:
    return [{"note_id": i, "text": f"note {i}"} for i in ids]


def held(path: Path) -> set[str]:
    """The ids of ASKED that a full read of the table finds."""
    stored = DeltaTable(str(path)).to_pyarrow_table(columns=["note_id"], engine="datafusion")
    return set(ASKED) & {str(v) for v in stored.column("note_id").to_pylist()}


def test_present_follows_appends_deletes_compaction_and_other_writers(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    assert table.present("note_id", ASKED) == set()  # no table yet
    table.append(notes("a", "b"), "first")
    assert table.present("note_id", ASKED) == {"a", "b"} == held(path)
    assert table.present("note_id", []) == set()
    other = Table(path, NOTES)  # another process's handle on the same table
    other.append(notes("c"), "second")
    write_deltalake(str(path), pa.Table.from_pylist(notes("d", "x"), schema=NOTES), mode="append")
    assert table.present("note_id", ASKED) == {"a", "b", "c", "d"} == held(path)
    other.delete("note_id", ["b"], "drop b")  # rewrites the file that held b: read again whole
    assert table.present("note_id", ASKED) == {"a", "c", "d"} == held(path)
    table.append(notes("e"), "third")
    DeltaTable(str(path)).optimize.compact()  # every live file replaced by one
    assert Table(path, NOTES).present("note_id", ASKED) == {"a", "c", "d", "e"} == held(path)
    assert table.present("note_id", ASKED) == {"a", "c", "d", "e"}


def test_present_agrees_with_keys_on_a_table_made_again(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    for i in ("a", "b", "c"):
        table.append(notes(i), "old")
    assert table.present("note_id", ASKED) == {"a", "b", "c"}
    shutil.rmtree(path)
    remade = Table(path, NOTES)
    for i in ("d", "e", "f", "a"):  # as many versions as before and one more
        remade.append(notes(i), "new")
    assert table.present("note_id", ASKED) == {"a", "d", "e", "f"} == held(path)
    assert table.present("note_id", ASKED) == set(ASKED) & table.keys("note_id")


def test_present_names_a_data_file_that_does_not_read(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    Table(path, NOTES).append(notes("a"), "first")
    (data,) = path.glob("*.parquet")
    data.write_bytes(b"x" * data.stat().st_size)  # the size its commit says, not parquet
    with pytest.raises(StoreDamageError, match="does not read as parquet") as caught:
        Table(path, NOTES).present("note_id", ["a"])
    assert caught.value.path == str(data)


def test_an_answer_is_reused_only_while_the_live_files_stay_the_same(tmp_path: Path) -> None:
    """What a commit asks twice (planning, then the journal's check of the same ids) is
    answered once; a commit by another writer in between is seen by the second asking."""
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    table.append(notes("a", "b"), "first")
    assert table.present("note_id", ["a", "c", "d"]) == {"a"}
    assert table.present("note_id", ["c", "a"]) == {"a"}  # a subset of what was asked
    Table(path, NOTES).append(notes("c"), "another writer")
    assert table.present("note_id", ["c", "a"]) == {"a", "c"} == held(path) & {"a", "c"}
    write_deltalake(str(path), pa.Table.from_pylist(notes("d"), schema=NOTES), mode="append")
    assert table.present("note_id", ["d"]) == {"d"}
    Table(path, NOTES).delete("note_id", ["a"], "drop a")
    assert table.present("note_id", ["a", "d"]) == {"d"} == held(path) & {"a", "d"}
