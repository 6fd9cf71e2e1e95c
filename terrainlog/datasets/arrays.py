"""Reading the segments of a dataset into one (segments, rows, samples) array.

Logs are read one at a time, in log order, each in one pass with `NormalizedLog.read_many`,
and all their segments are cut from the decoded channels, so only one log's channels are in
memory besides the result. A log whose decoded channels would exceed `cache_bytes` is read in
spans of clock samples that each fit (a single segment longer than that is read alone).
Segments whose length differs from the dataset's are resampled linearly; a resampled sample
is valid when both samples it is interpolated from are.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from terrainlog.datasets.model import DatasetError
from terrainlog.normalized import NormalizedLog
from terrainlog.normalized.reader import Samples
from terrainlog.store import Store

__all__ = ["DEFAULT_CACHE_BYTES", "Layout", "read_segments"]

DEFAULT_CACHE_BYTES = 256 << 20
_BATCH_BYTES = 32 << 20  # the temporaries of one batch of cut segments

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
Bools = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Layout:
    """What X holds: rows ("channel/field"), samples per segment and the value type."""

    channel_names: tuple[str, ...]
    length: int
    dtype: str

    def channels(self) -> dict[str, list[str]]:
        """{channel: fields}, in X's row order (rows come channel by channel)."""
        out: dict[str, list[str]] = {}
        for name in self.channel_names:
            channel, _sep, field = name.partition("/")
            if channel in out and next(reversed(out)) != channel:
                raise DatasetError(f"rows of channel {channel} are not together: {name}")
            out.setdefault(channel, []).append(field)
        return out


@dataclass(frozen=True)
class _Span:
    first: int  # rows first..stop of the frame
    stop: int
    begin: int  # clock samples begin..end of the log
    end: int


def read_segments(
    store: Store, frame: pd.DataFrame, layout: Layout, cache_bytes: int = DEFAULT_CACHE_BYTES
) -> tuple[npt.NDArray[np.floating], Bools]:
    """X (segments, rows, length) and valid (segments, length) for the frame's segments, which
    are sorted by log and start (the canonical order)."""
    n = len(frame)
    values = np.empty((n, len(layout.channel_names), layout.length), dtype=layout.dtype)
    valid = np.empty((n, layout.length), dtype=bool)
    channels = layout.channels()
    per_sample = 8 * len(layout.channel_names) + len(channels)
    budget = max(cache_bytes // per_sample, 1)
    starts = frame["start_index"].to_numpy(np.int64)
    ends = frame["end_index"].to_numpy(np.int64)
    for first, stop, log_row, name in _logs(frame):
        with store.open_log(log_row, columnar=True) as log:
            _check_channels(log, channels, name)
            whole = [_Span(first, stop, 0, log.sample_count)]
            spans = (
                whole if log.sample_count <= budget else _spans(starts, ends, first, stop, budget)
            )
            for span in spans:
                read = log.read_many(dict(channels), span.begin, span.end, copy=False)
                _fill_span(values, valid, read, span, starts=starts, ends=ends)
    return values, valid


def _logs(frame: pd.DataFrame) -> Iterator[tuple[int, int, dict[str, Any], str]]:
    """(first row, stop row, the log's row as `Store.open_log` takes it, log name) of each
    log's run of rows."""
    log_ids = frame["log_id"].to_numpy()
    breaks = np.flatnonzero(log_ids[1:] != log_ids[:-1]) + 1
    bounds = [0, *breaks.tolist(), len(frame)]
    shas, names = frame["object_sha256"].to_numpy(), frame["log_name"].to_numpy()
    for first, stop in itertools.pairwise(bounds):
        if stop > first:
            row: dict[str, Any] = {"log_id": str(log_ids[first]), "name": str(names[first])}
            row |= {"object_sha256": str(shas[first]), "object_bytes": None}
            yield first, stop, row, str(names[first])


def _check_channels(log: NormalizedLog, channels: dict[str, list[str]], name: str) -> None:
    for channel, fields in channels.items():
        have = log.channels.get(channel)
        missing = fields if have is None else [f for f in fields if f not in have.fields]
        if missing:
            raise DatasetError(f"log {name} ({log.path}) has no {channel}/{missing[0]}")


def _spans(starts: I64, ends: I64, first: int, stop: int, budget: int) -> Iterator[_Span]:
    """Runs of rows first..stop whose clock samples fit `budget` (rows sorted by start)."""
    i = first
    while i < stop:
        begin, end, j = int(starts[i]), int(ends[i]), i + 1
        while j < stop and max(end, int(ends[j])) - begin <= budget:
            end = max(end, int(ends[j]))
            j += 1
        yield _Span(i, j, begin, end)
        i = j


@dataclass(frozen=True)
class _Grid:
    """Where the output samples of a run of segments lie in the span's clock samples: for
    each segment and output sample, the two samples it lies between (relative to the span's
    start), the fraction of the way from the first, and where that fraction is 0 (the
    sample is the first one, taken as it is)."""

    before: I64  # (segments, length)
    after: I64
    frac: F64
    exact: Bools

    @classmethod
    def of(cls, starts: I64, ends: I64, span: _Span, length: int) -> _Grid:
        lo, hi = starts[span.first : span.stop], ends[span.first : span.stop]
        last = np.maximum(hi - lo - 1, 0)
        where = _unit_grid(length)[None, :] * last.astype(np.float64)[:, None]
        before = np.floor(where).astype(np.int64)
        after = np.minimum(before + 1, last[:, None])
        frac = where - before
        offset = (lo - span.begin)[:, None]
        before += offset
        after += offset
        return cls(before, after, frac, frac <= 0)


@functools.lru_cache(maxsize=8)
def _unit_grid(length: int) -> F64:
    grid = np.linspace(0.0, 1.0, length)
    grid.flags.writeable = False
    return grid


def _fill_span(
    values: npt.NDArray[np.floating],
    valid: Bools,
    read: dict[str, Samples],
    span: _Span,
    *,
    starts: I64,
    ends: I64,
) -> None:
    """Cut the span's segments from its decoded channels into X and valid, in batches whose
    temporaries stay near _BATCH_BYTES: a batch of segments of the dataset's length is
    sliced, any other is resampled on one grid shared by its channels and valid."""
    length = values.shape[2]
    ok = functools.reduce(np.logical_and, [samples.valid for samples in read.values()])
    sliced = _same_length(starts, ends, span, length)
    if sliced:
        offsets = starts[span.first : span.stop] - span.begin
        windows = np.lib.stride_tricks.sliding_window_view(ok, length)
        valid[span.first : span.stop] = windows[offsets]
    step = max(_BATCH_BYTES // max(8 * values.shape[1] * length * 3, 1), 1)
    for a in range(span.first, span.stop, step):
        part = _Span(a, min(a + step, span.stop), span.begin, span.end)
        target = values[part.first : part.stop]
        grid = None if sliced else _Grid.of(starts, ends, part, length)
        if grid is not None:
            after = np.take(ok, grid.after) | grid.exact
            valid[part.first : part.stop] = np.take(ok, grid.before) & after
        if grid is not None and not _same_length(starts, ends, part, length):
            _each_channel(target, read, functools.partial(_resample_into, grid=grid))
        else:
            offsets = (starts[part.first : part.stop] - part.begin).tolist()
            _each_channel(target, read, functools.partial(_slice_into, offsets=offsets))


def _each_channel(
    target: npt.NDArray[np.floating],
    read: dict[str, Samples],
    fill: Callable[[npt.NDArray[np.floating], F64], None],
) -> None:
    """fill(rows of target, the channel's values) for each channel, in X's row order."""
    row = 0
    for samples in read.values():
        rows = slice(row, row + samples.values.shape[0])
        fill(target[:, rows], samples.values)
        row = rows.stop


def _same_length(starts: I64, ends: I64, span: _Span, length: int) -> bool:
    return bool(np.all(ends[span.first : span.stop] - starts[span.first : span.stop] == length))


def _slice_into(out: npt.NDArray[np.floating], data: F64, offsets: list[int]) -> None:
    """out[i] = the `length` samples of data (rows, span samples) from offsets[i]."""
    length = out.shape[2]
    # one slice copy per segment beats a gather of all: it reads and writes rows
    for i, offset in enumerate(offsets):
        out[i] = data[:, offset : offset + length]


def _resample_into(out: npt.NDArray[np.floating], data: F64, grid: _Grid) -> None:
    """out (segments, rows, length) = data (rows, span samples) interpolated linearly at the
    grid: left + (right - left) * frac, or left itself where frac is 0."""
    left = np.take(data, grid.before, axis=1)  # (rows, segments, length)
    mixed = np.take(data, grid.after, axis=1)
    np.subtract(mixed, left, out=mixed)
    np.multiply(mixed, grid.frac, out=mixed)
    np.add(mixed, left, out=mixed)
    np.copyto(mixed, left, where=grid.exact)
    out[...] = mixed.transpose(1, 0, 2)
