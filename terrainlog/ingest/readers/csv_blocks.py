"""The CSV hot path: one file streamed through pyarrow's reader, block by block, into the
series spill. It never words an error itself: whatever it cannot take (a ragged line, text in
a number column, a missing column, a doubtful time) raises `NotFast`, and the pandas path in
csv.py reads the file again to name the offending line and column."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.csv as pacsv

from terrainlog.channels import channel as canonical
from terrainlog.ingest.series import RawSeries, SeriesBuilder
from terrainlog.profiles import CsvFileSpec, Profile
from terrainlog.profiles.model import TIME_UNITS

__all__ = ["BLOCK_BYTES", "FileRead", "NotFast", "read_blocks"]

BLOCK_BYTES = 1 << 20  # bytes of CSV text per block: with 4 MB, read-ahead held ~150 MB
SPILL_AFTER = 8 << 20  # bytes of values held before a series spills to its file
# Files of more blocks give their buffers back to the system when read; releasing after
# every file cost a BorealTC ingest 0.07 s of CPU and the next file's page faults.
RELEASE_AFTER_BLOCKS = 4
NULLS = ["", "nan", "NaN"]  # as the pandas path reads them (keep_default_na=False)
INT64_NS = 2.0**63

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class NotFast(Exception):  # noqa: N818 - a signal to take the slow path, not an error
    """The file needs the pandas path (which names what is wrong, or reads it anyway)."""


@dataclass
class FileRead:
    """The channels one CSV file holds, and its label column as (t_ns, codes, names)."""

    columns: list[str]
    series: dict[str, RawSeries] = field(default_factory=dict)
    labels: tuple[I64, F64, list[str]] | None = None


class _Labels:
    """A label column gathered block by block as ids of its raw values (4 bytes a row)."""

    def __init__(self) -> None:
        self.raw: dict[str, int] = {}
        self.blocks: list[npt.NDArray[np.int32]] = []

    def add(self, column: pa.Array) -> None:
        if not isinstance(column, pa.DictionaryArray):
            raise NotFast("label column not dictionary encoded")
        values = [self._id(v) for v in column.dictionary.to_pylist()]
        lookup = np.array([*values, self._id("")], dtype=np.int32)
        self.blocks.append(lookup[_filled(column.indices, len(values))])

    def _id(self, value: str | None) -> int:
        return self.raw.setdefault(value or "", len(self.raw))

    def finish(self, normalise: object) -> tuple[F64, list[str]]:
        assert callable(normalise)
        norm = [str(normalise(v)) for v in self.raw]
        names = sorted({n for n in norm if n})
        code_of = np.array([names.index(n) if n else -1 for n in norm] or [-1], dtype=float)
        ids = np.concatenate(self.blocks) if self.blocks else np.empty(0, np.int32)
        return code_of[ids], names


def _header(path: Path) -> list[str]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            header = next(csv.reader(f), None)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise NotFast(str(exc)) from exc
    if not header or len(set(header)) != len(header) or not all(header):
        raise NotFast("empty, duplicate or missing column names")
    return header


def _wanted(spec: CsvFileSpec, profile: Profile, header: list[str]) -> dict[str, pa.DataType]:
    """The columns to convert and their types; NotFast when one of them is missing."""
    types: dict[str, pa.DataType] = {spec.time_column: pa.float64()}
    for chan in profile.channels.values():
        if chan.file == spec.role:
            types.update({f.source: pa.float64() for f in chan.fields})
    terrain = profile.terrain
    if terrain.column_file == spec.role and terrain.column in header:
        assert terrain.column is not None
        types[terrain.column] = pa.dictionary(pa.int32(), pa.string())
    if any(c not in header for c in types):
        raise NotFast("a column is missing")
    return types


def _view(column: pa.Array, dtype: type[np.generic]) -> npt.NDArray[Any]:
    """A primitive column without nulls as a read-only numpy view of its data buffer
    (pyarrow's `to_numpy` goes through its pandas conversion, which imports pandas: 0.2 s)."""
    assert column.null_count == 0
    data = column.buffers()[1]
    size = np.dtype(dtype).itemsize
    if data is None:
        return np.empty(0, dtype)
    return np.frombuffer(data, dtype, count=len(column), offset=column.offset * size)


def _filled(indices: pa.Array, fill: int) -> npt.NDArray[np.int32]:
    """Dictionary indices (int32) as numpy with `fill` where null (what `fill_null` gives,
    without importing pyarrow.compute: 25 ms of an ingest's start)."""
    if indices.type != pa.int32():
        raise NotFast(f"label column indexed by {indices.type}")
    if not indices.null_count:
        return _view(indices, np.int32)
    start, n = indices.offset, len(indices)
    data = indices.buffers()[1]
    idx = np.frombuffer(data, np.int32, count=n, offset=start * 4).copy()
    bits = np.unpackbits(np.frombuffer(indices.buffers()[0], np.uint8), bitorder="little")
    idx[bits[start : start + n] == 0] = fill
    return idx


def _f64(column: pa.Array) -> F64:
    """A float64 column as numpy, nulls (empty, nan) as NaN."""
    if column.null_count:
        column = column.fill_null(np.nan)
    return _view(column, np.float64)


def _batches(path: Path, types: dict[str, pa.DataType]) -> Iterator[pa.RecordBatch]:
    """The wanted columns of a CSV file, a block at a time. Streamed whatever the file's
    size: parsing a small file whole (`read_csv`) spreads it over pyarrow's threads and
    saved a third of the parse on BorealTC, but its threads' buffers stayed, about 5 MB on
    the peak of a one-run ingest."""
    reader: Iterator[pa.RecordBatch] = pacsv.open_csv(
        path,
        read_options=pacsv.ReadOptions(block_size=BLOCK_BYTES, use_threads=True),
        convert_options=pacsv.ConvertOptions(
            column_types=types,
            include_columns=list(types),
            null_values=NULLS,
            strings_can_be_null=True,
        ),
    )
    return iter(reader)


def _time_block(column: pa.Array, spec: CsvFileSpec) -> I64:
    seconds = _f64(column)
    ns = seconds * TIME_UNITS[spec.time_unit]
    if not np.isfinite(ns).all() or (ns >= INT64_NS).any():
        raise NotFast("a time the slow path names")
    return np.round(ns).astype(np.int64)


def _builders(
    path: Path, spec: CsvFileSpec, profile: Profile, spill_dir: Path
) -> dict[str, SeriesBuilder]:
    return {
        name: SeriesBuilder(
            name,
            [f.name for f in chan.fields],
            [canonical(name).unit_of(f.name) or "" for f in chan.fields],
            path.name,
            spill_dir / f"{name}.f64",
            memory_limit=SPILL_AFTER,
        )
        for name, chan in profile.channels.items()
        if chan.file == spec.role
    }


def read_blocks(path: Path, spec: CsvFileSpec, profile: Profile, spill_dir: Path) -> FileRead:
    """The channels of one CSV file, read block-wise; `NotFast` where pandas must look."""
    if spec.time_unit == "iso8601" or spec.time_unit not in TIME_UNITS:  # text: pandas parses it
        raise NotFast("time as text")
    header = _header(path)
    types = _wanted(spec, profile, header)
    terrain = profile.terrain
    label_column = terrain.column if terrain.column in types and terrain.column else None
    builders = _builders(path, spec, profile, spill_dir)
    labels = _Labels() if label_column else None
    times: list[I64] = []
    blocks = 0
    try:
        for batch in _batches(path, types):
            blocks += 1
            t_ns = _time_block(batch.column(spec.time_column), spec)
            for name, builder in builders.items():
                fields = profile.channels[name].fields
                values = np.empty((len(t_ns), len(fields)))
                for j, f in enumerate(fields):
                    values[:, j] = _f64(batch.column(f.source)) * f.factor + f.offset
                builder.extend(t_ns, values)
            if labels is not None and label_column is not None:
                labels.add(batch.column(label_column))
                times.append(t_ns)
    except (pa.ArrowException, UnicodeDecodeError) as exc:
        raise NotFast(str(exc)) from exc
    finally:
        if blocks > RELEASE_AFTER_BLOCKS:  # the blocks' buffers, back to the system; a small
            pa.default_memory_pool().release_unused()  # file's are reused by the next file
    out = FileRead(columns=header, series={n: b.finish() for n, b in builders.items()})
    if any(len(s) == 0 for s in out.series.values()) or (not builders and not times):
        raise NotFast("no rows")
    if labels is not None:
        codes, names = labels.finish(terrain.normalise)
        out.labels = (np.concatenate(times) if times else np.empty(0, np.int64), codes, names)
        if len(codes) == 0:
            raise NotFast("no rows")
    return out
