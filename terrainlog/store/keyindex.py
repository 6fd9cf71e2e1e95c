"""Which ids a key column holds, kept beside the table so that a process need not read it.

A commit asks `Table.present` which of its new ids a table holds already (the planning, then
the journal's check). In a store of 10^6 segments and label events, reading the whole key
column in every process to answer that was most of what an ingest into a large store paid
beyond an ingest into an empty one. A `KeyIndex` holds the ids of a table's key column as
sorted 64-bit integers (the store's ids are 16 lowercase hex digits, the first 64 bits of a
sha256; any other value is kept apart as a string, so the answer is exact either way) with
the names of the data files they came from, and it is kept in the store's cache
(`cache/keys/<table>/<column>.idx`): the next process loads it and reads only the data
files added since.

The index is derived data and is believed only after checks: its form, the CRC-32 of its
ids (against a torn or damaged file: 10 MB of ids check in a millisecond, a sha256 of them
takes ten), and that every data file it names is still live at the version asked about (a data
file never changes once written, so the ids of a live file are those it was made from). A
table that lost a file since (a delete, a roll-back, a compaction, a table made again at the
same place) is read again whole; a table with deletion vectors is never answered from it
(`Table.present` asks deltalake then). An index that fails a check is ignored and written
again. It is written again (a temporary file renamed over it, never synced: a torn one
fails its digest) once SAVE_AFTER data files came since it was written. Stores on S3 keep
it in the process only.
"""

from __future__ import annotations

import json
import time
import uuid
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from terrainlog.store.files import StorePath, open_regular

__all__ = [
    "INDEX_FOLDER",
    "SAVE_AFTER",
    "SAVE_IDS",
    "KeyIndex",
    "index_path",
    "load_index",
    "save_index",
]

INDEX_FOLDER = ("cache", "keys")
SAVE_AFTER = 16  # data files read since the index was written before it is written again
SAVE_IDS = 1 << 16  # or ids read since then
FORMAT = 2
MAGIC = b"terrainlog-key-index\n"
MAX_HEADER = 64 << 20
TORN_AFTER_S = 600  # a temporary index file this old was left by a killed writer
MARKER = "terrainlog-store.json"  # the store's marker (store.MARKER; no import cycle)

U64 = npt.NDArray[np.uint64]
_EMPTY: U64 = np.zeros(0, np.uint64)
_HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEX[_c] = _i


def split_ids(values: pa.Array | pa.ChunkedArray) -> tuple[U64, list[str], npt.NDArray[np.bool_]]:
    """The values (strings, nulls dropped) as (those of 16 lowercase hex digits as 64-bit
    integers, the others as strings, which of the non-null values were hex) : the integer
    of an id is the id read as a hexadecimal number, one integer per id and back."""
    array = values.combine_chunks() if isinstance(values, pa.ChunkedArray) else values
    if array.type != pa.string():  # (a cast imports pyarrow.compute, 25 ms)
        array = array.cast(pa.string())
    if array.null_count:
        import pyarrow.compute as pc  # here: ids are never null in the store's tables

        array = pc.drop_null(array)
    if not len(array):
        return _EMPTY, [], np.zeros(0, np.bool_)
    # The buffers viewed directly: `to_numpy` on Arrow arrays goes through pyarrow's pandas
    # conversion, which imports pandas (a CLI ingest runs without it: ingest/startup.py).
    offsets = np.frombuffer(array.buffers()[1], np.int32)[
        array.offset : array.offset + len(array) + 1
    ]
    hexed = np.diff(offsets) == 16
    ids = _EMPTY
    if hexed.any():
        data = np.frombuffer(array.buffers()[2], np.uint8)
        if hexed.all():
            raw = data[offsets[0] : offsets[-1]].reshape(-1, 16)
        else:
            starts = offsets[:-1][hexed]
            raw = data[starts[:, None] + np.arange(16)]
        nibbles = _HEX[raw]
        good = ~(nibbles == 255).any(axis=1)
        packed = np.ascontiguousarray((nibbles[good, 0::2] << 4) | nibbles[good, 1::2])
        ids = packed.view(">u8").ravel().astype(np.uint64)
        where = np.flatnonzero(hexed)
        hexed[where[~good]] = False
    others: list[str] = []
    if not hexed.all():  # rare (the store's ids are hex): in Python, no pyarrow.compute
        values = array.to_pylist()
        others = [str(values[i]) for i in np.flatnonzero(~hexed)]
    return ids, others, hexed


def _contains(sorted_ids: U64, ids: U64) -> npt.NDArray[np.bool_]:
    if not len(sorted_ids) or not len(ids):
        return np.zeros(len(ids), np.bool_)
    at = np.searchsorted(sorted_ids, ids)
    at[at == len(sorted_ids)] = 0
    found: npt.NDArray[np.bool_] = sorted_ids[at] == ids
    return found


@dataclass
class KeyIndex:
    """The ids of a key column over the data files `files`: `ids` (sorted) as written to the
    cache, `runs` (each sorted) from files read since, `others` those not in hex form."""

    files: frozenset[str] = frozenset()
    ids: U64 = field(default_factory=lambda: _EMPTY)
    runs: list[U64] = field(default_factory=list)
    others: frozenset[str] = frozenset()
    unsaved: int = 0  # data files read since it was written (or all, never written)

    def grown(self, names: list[str], columns: Iterable[pa.Array | pa.ChunkedArray]) -> KeyIndex:
        """This index and the ids of the data files `names` (their key `columns`); self
        stays as it is."""
        runs, others = list(self.runs), set(self.others)
        for column in columns:
            ids, rest, _ = split_ids(column)
            if len(ids):
                runs.append(np.sort(ids))
            others.update(rest)
        return KeyIndex(
            self.files | frozenset(names),
            self.ids,
            runs,
            frozenset(others),
            self.unsaved + len(names),
        )

    @property
    def due(self) -> bool:
        """Whether to write it (again): SAVE_AFTER data files or SAVE_IDS ids came since
        it was last written (a table compacted into a few large files counts by its ids)."""
        return self.unsaved >= SAVE_AFTER or sum(len(r) for r in self.runs) >= SAVE_IDS

    def present(self, values: Iterable[str]) -> set[str]:
        """Those of `values` the column holds."""
        wanted = list(dict.fromkeys(values))
        if not wanted:
            return set()
        ids, rest, hexed = split_ids(pa.array(wanted, pa.string()))
        hit = np.zeros(len(ids), np.bool_)
        for run in (self.ids, *self.runs):
            hit |= _contains(run, ids)
        as_hex = [w for w, h in zip(wanted, hexed.tolist(), strict=True) if h]
        found = {w for w, h in zip(as_hex, hit.tolist(), strict=True) if h}
        return found | (set(rest) & self.others)

    def merged(self) -> KeyIndex:
        """The same index with its runs merged into `ids` (what is written)."""
        if not self.runs:
            return self
        ids = np.sort(np.concatenate([self.ids, *self.runs]))
        return KeyIndex(self.files, ids, [], self.others, self.unsaved)


def index_path(table: StorePath, column: str) -> Path | None:
    """Where the index of `column` of the store table at `table` lies; None for a table
    that is not a folder store's own (`<store>/tables/<name>`) or on S3."""
    if not isinstance(table, Path) or table.parent.name != "tables":
        return None
    root = table.parent.parent
    if not (root / MARKER).is_file():
        return None
    folder = root.joinpath(*INDEX_FOLDER)
    if folder.parent.is_symlink() or folder.is_symlink():  # never written through a link
        return None
    return folder / table.name / f"{column}.idx"


def load_index(table: StorePath, column: str) -> KeyIndex | None:
    """The index kept for `column` of `table`, or None where there is none or it fails a
    check (form, digest)."""
    path = index_path(table, column)
    if path is None:
        return None
    try:
        with open_regular(path) as f:
            if f.read(len(MAGIC)) != MAGIC:
                return None
            size = int.from_bytes(f.read(8), "little")
            if size > MAX_HEADER:
                return None
            header = json.loads(f.read(size))
            data = f.read()
        if header.get("format") != FORMAT or header.get("column") != column:
            return None
        if len(data) != 8 * int(header["count"]):
            return None
        if zlib.crc32(data) != header["crc32"]:
            return None
        ids = np.frombuffer(data, "<u8").astype(np.uint64, copy=False)
        return KeyIndex(
            frozenset(str(n) for n in header["files"]),
            ids,
            [],
            frozenset(str(v) for v in header["others"]),
            0,
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None


def save_index(table: StorePath, column: str, index: KeyIndex) -> KeyIndex:
    """Write `index` (merged) to the cache; returns it as written (merged, and not due
    again for SAVE_AFTER files, also where it cannot be written: on S3, a read-only store,
    a full disk)."""
    merged = index.merged()
    merged = KeyIndex(merged.files, merged.ids, [], merged.others, 0)
    path = index_path(table, column)
    if path is None:
        return merged
    data = merged.ids.astype("<u8", copy=False).tobytes()
    header = json.dumps(
        {
            "format": FORMAT,
            "column": column,
            "count": len(merged.ids),
            "crc32": zlib.crc32(data),
            "files": sorted(merged.files),
            "others": sorted(merged.others),
        }
    ).encode()
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        for torn in path.parent.glob(f".{path.name}.*.tmp"):  # a writer killed mid-write
            if time.time() - torn.stat().st_mtime > TORN_AFTER_S:
                torn.unlink(missing_ok=True)
        with tmp.open("xb") as f:
            f.write(MAGIC + len(header).to_bytes(8, "little") + header + data)
        tmp.replace(path)
    except OSError:
        tmp.unlink(missing_ok=True)
    return merged
