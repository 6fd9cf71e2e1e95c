"""Raw per-channel samples as they come out of a source, before the common clock.

Readers append rows to a `SeriesBuilder`. Values spill to a file in the ingest's staging
folder once they pass a size limit, so a bag of several GB is read in bounded memory; the
timestamps (8 bytes per sample) spill beside them and are read back as one array at the end,
so that the series never holds its times twice (chunks and their concatenation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
import numpy.typing as npt

__all__ = ["RawSeries", "SeriesBuilder", "SpilledValues"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class SpilledValues:
    """A (rows, fields) float64 array in a file, read on demand.

    Unlike a memmap, the pages it reads do not stay resident in the process, so walking a
    series of several GB keeps memory flat. Supports the indexing ingest uses: row slices and
    integer row arrays.
    """

    dtype = np.dtype(np.float64)
    ndim = 2

    def __init__(self, path: Path, rows: int, width: int) -> None:
        self.path = path
        self.shape = (rows, width)

    def __len__(self) -> int:
        return self.shape[0]

    def _span(self, start: int, stop: int) -> F64:
        rows, width = self.shape
        start, stop = max(start, 0), min(stop, rows)
        count = max(stop - start, 0) * width
        data = np.fromfile(self.path, dtype=np.float64, count=count, offset=start * width * 8)
        return data.reshape(-1, width)

    def __getitem__(self, key: object) -> F64:
        if isinstance(key, tuple):  # rows first, then anything numpy takes for columns
            rows: F64 = self[key[0]]
            return np.asarray(rows[(slice(None), *key[1:])], dtype=np.float64)
        if isinstance(key, slice):
            start, stop, step = key.indices(self.shape[0])
            return self._span(start, stop)[::step] if step > 0 else np.asarray(self)[key]
        index = np.asarray(key)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        if index.size == 0:
            return np.empty((0, self.shape[1]))
        lo, hi = int(index.min()), int(index.max()) + 1
        picked: F64 = self._span(lo, hi)[index - lo]
        return picked

    def __array__(self, dtype: npt.DTypeLike | None = None, copy: bool | None = None) -> F64:
        data = self._span(0, self.shape[0])
        return data if dtype is None else np.asarray(data, dtype=dtype)


@dataclass
class RawSeries:
    """One canonical channel of one source: timestamps in ns and a (samples, fields) array."""

    channel: str
    fields: list[str]
    units: list[str]
    t_ns: I64
    values: F64  # or SpilledValues, which reads from disk what is sliced
    origin: str  # the file or topic it came from
    categorical: bool = False
    labels: list[str] = field(default_factory=list)  # code i means labels[i]; -1 unlabelled

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


class SeriesBuilder:
    """Collects rows of one channel; spills values to `spill_path` past `memory_limit` bytes."""

    def __init__(
        self,
        channel: str,
        fields: Sequence[str],
        units: Sequence[str],
        origin: str,
        spill_path: Path,
        *,
        categorical: bool = False,
        chunk_rows: int = 8192,
        memory_limit: int = 32 << 20,
        scale: F64 | None = None,
        offset: F64 | None = None,
    ) -> None:
        self.channel = channel
        self.fields = list(fields)
        self.units = list(units)
        self.origin = origin
        self.categorical = categorical
        self.labels: list[str] = []
        self._spill_path = spill_path
        self._scale = scale  # applied to appended rows (unit conversion), per field
        self._offset = offset
        self._chunk_rows = chunk_rows
        self._memory_limit = memory_limit
        self._rows: list[Sequence[float]] = []
        self._row_t: list[int] = []
        self._t_chunks: list[I64] = []
        self._v_chunks: list[F64] = []
        self._held_bytes = 0
        self._spill: BinaryIO | None = None  # open once values spill to disk
        self._t_spill: BinaryIO | None = None  # the timestamps, from the same moment
        self._count = 0

    def append(self, t_ns: int, row: Sequence[float]) -> None:
        self._row_t.append(t_ns)
        self._rows.append(row)
        if len(self._rows) >= self._chunk_rows:
            self._flush_rows()

    def extend(self, t_ns: I64, values: F64) -> None:
        self._flush_rows()
        self._add_chunk(np.asarray(t_ns, dtype=np.int64), np.asarray(values, dtype=np.float64))

    def _flush_rows(self) -> None:
        if not self._rows:
            return
        t = np.asarray(self._row_t, dtype=np.int64)
        v = np.asarray(self._rows, dtype=np.float64).reshape(len(self._rows), len(self.fields))
        if self._scale is not None:
            v *= self._scale
        if self._offset is not None:
            v += self._offset
        self._rows, self._row_t = [], []
        self._add_chunk(t, v)

    @property
    def _t_spill_path(self) -> Path:
        return self._spill_path.with_name(self._spill_path.name + ".t")

    def _add_chunk(self, t: I64, v: F64) -> None:
        self._count += len(t)
        if self._spill is None or self._t_spill is None:
            self._t_chunks.append(t)
            self._v_chunks.append(v)
            self._held_bytes += v.nbytes
            if self._held_bytes > self._memory_limit:
                self._spill = self._spill_path.open("wb")
                self._t_spill = self._t_spill_path.open("wb")
                for t_chunk, chunk in zip(self._t_chunks, self._v_chunks, strict=True):
                    t_chunk.tofile(self._t_spill)
                    chunk.tofile(self._spill)
                self._t_chunks, self._v_chunks = [], []
        else:
            t.tofile(self._t_spill)
            v.tofile(self._spill)

    def finish(self) -> RawSeries:
        self._flush_rows()
        n, width = self._count, len(self.fields)
        if self._spill is not None and self._t_spill is not None:
            self._spill.close()
            self._t_spill.close()
            t = np.fromfile(self._t_spill_path, dtype=np.int64)  # one array, read once
            self._t_spill_path.unlink()
            values: F64 = SpilledValues(self._spill_path, n, width)  # type: ignore[assignment]
        elif self._v_chunks:
            t = np.concatenate(self._t_chunks)
            values = np.concatenate(self._v_chunks)
        else:
            t = np.empty(0, np.int64)
            values = np.empty((0, width), np.float64)
        return RawSeries(
            channel=self.channel,
            fields=self.fields,
            units=self.units,
            t_ns=t,
            values=values,
            origin=self.origin,
            categorical=self.categorical,
            labels=list(self.labels),
        )
