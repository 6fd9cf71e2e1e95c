"""`Table.added`: the rows of the data files added since a set of files, read file by file;
a compaction's rewritten files come back with the files they replaced as removed."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from terrainlog.store import Store, Table
from terrainlog.store.maintenance import optimize_table

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])


def notes(*ids: str) -> list[dict[str, str | None]]:
    return [{"note_id": i, "text": f"note {i}"} for i in ids]


def test_added_reads_only_new_files_then_a_compaction_comes_back_as_known_rows(
    tmp_path: Path,
) -> None:
    store = Store.open(tmp_path / "store", create=True)
    path = store.root / "notes"
    table = Table(path, NOTES)
    empty = table.added()
    assert (empty.version, empty.files, empty.rows.num_rows, empty.whole) == (None, set(), 0, True)
    for i in range(5):
        table.append(notes(f"n{i}"), f"note {i}")
    whole = table.added()
    assert whole.whole and whole.read == 5 and whole.live_rows == 5
    assert sorted(whole.rows.column("note_id").to_pylist()) == [f"n{i}" for i in range(5)]
    other = Table(path, NOTES)  # another process's writer
    other.append(notes("x", "y"), "two more")
    other.append(notes("z"), "one more")
    since = table.added(whole.files)
    assert not since.whole and since.read == 2 and not since.removed
    assert sorted(since.rows.column("note_id").to_pylist()) == ["x", "y", "z"]
    assert since.rows.schema == NOTES and since.version == whole.version + 2  # type: ignore[operator]
    assert table.added(since.files).read == 0  # nothing new: nothing read

    optimize_table(store, table, retention_hours=0.0)
    compacted = table.added(since.files)
    assert compacted.removed == since.files and compacted.read == len(compacted.files) == 1
    assert sorted(compacted.rows.column("note_id").to_pylist()) == sorted(
        [f"n{i}" for i in range(5)] + ["x", "y", "z"]
    )
    assert compacted.live_rows == 8
