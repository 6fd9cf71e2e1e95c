"""A table's own deltalake handle and its key sets: what other writers commit is seen, a
table made again at the same place is read afresh, and the keys are those of a full read."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pytest
from deltalake import write_deltalake

from terrainlog.store import StoreDamageError, Table
from terrainlog.store.damage import scan_table

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])


def notes(*ids: str) -> list[dict[str, str | None]]:
    return [{"note_id": i, "text": f"note {i}"} for i in ids]


def read_ids(table: Table) -> set[str]:
    return set(table.read().column("note_id").to_pylist())


def test_keys_and_reads_follow_appends_deletes_and_other_writers(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    assert table.keys("note_id") == frozenset()
    table.append(notes("a", "b"), "first")
    assert table.keys("note_id") == {"a", "b"}
    other = Table(path, NOTES)  # another handle on the same table, as another process has
    other.append(notes("c"), "second")
    write_deltalake(str(path), pa.Table.from_pylist(notes("d"), schema=NOTES), mode="append")
    assert table.keys("note_id") == {"a", "b", "c", "d"} == read_ids(table)
    assert table.version() == 2
    assert table.append(notes("e"), "third") == 3  # onto the others' commits, not over them
    other.delete("note_id", ["b"], "drop b")  # rewrites the data file that held b
    for handle in (table, other, Table(path, NOTES)):
        assert handle.keys("note_id") == {"a", "c", "d", "e"} == read_ids(handle)
        assert handle.version() == 4


def test_a_table_made_again_at_the_same_place_is_read_afresh(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    for i in range(3):
        table.append(notes(f"old{i}"), "old")
    assert table.version() == 2
    shutil.rmtree(path)
    remade = Table(path, NOTES)
    for i in range(4):  # as many versions as before and one more
        remade.append(notes(f"new{i}"), "new")
    assert table.version() == 3
    assert read_ids(table) == {"new0", "new1", "new2", "new3"} == table.keys("note_id")


def test_a_data_file_that_does_not_read_is_named(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    Table(path, NOTES).append(notes("a"), "first")
    (data,) = path.glob("*.parquet")
    size = data.stat().st_size
    data.write_bytes(b"x" * size)  # the size its commit says, not parquet
    with pytest.raises(StoreDamageError, match="does not read as parquet") as caught:
        Table(path, NOTES).keys("note_id")
    assert caught.value.path == str(data)


def test_a_live_file_with_a_deletion_vector_is_flagged(tmp_path: Path) -> None:
    path = tmp_path / "notes"
    table = Table(path, NOTES)
    table.append(notes("a"), "first")
    assert not scan_table(path).deletion_vectors
    (data,) = path.glob("*.parquet")
    vector = {"storageType": "u", "pathOrInlineDv": "ab^-aqEH.-t@S}K{vb[*k^", "sizeInBytes": 34}
    add = {
        "path": data.name,
        "size": data.stat().st_size,
        "partitionValues": {},
        "modificationTime": 0,
        "dataChange": True,
        "deletionVector": {**vector, "offset": 1, "cardinality": 1},
    }
    commit = [{"remove": {"path": data.name, "dataChange": True}}, {"add": add}]
    log = path / "_delta_log" / f"{1:020d}.json"
    log.write_text("\n".join(json.dumps(action) for action in commit) + "\n")
    scan = scan_table(path)
    assert scan.deletion_vectors and list(scan.live) == [data.name]
    log.unlink()
    assert not scan_table(path).deletion_vectors
