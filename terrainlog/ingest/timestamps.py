"""Timestamp policies: what happens to NaNs, duplicates, reordered samples and clock jumps.

| problem                                   | default                       | alternative |
|-------------------------------------------|-------------------------------|-------------|
| a row holding NaN or inf                  | drop the row, warn            | reject      |
| a sample earlier than the one before it,  | sort, warn                    | reject      |
|   by at most `reorder_window_s`           |                               |             |
| the same timestamp twice                  | keep the first, warn          | reject      |
| a backward step above `reorder_window_s`  | reject                        | (none)      |
| a forward step above `max_jump_s`         | reject                        | mark: a gap |

Dropped rows leave holes that the resampler treats like any other gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import numpy.typing as npt

from terrainlog.errors import SourceError
from terrainlog.ingest.series import RawSeries
from terrainlog.profiles import TimestampPolicy

__all__ = ["CleanSeries", "clean", "median_rate"]

I64 = npt.NDArray[np.int64]


CHUNK = 1 << 16  # samples a chunk-wise pass over the time axis holds at once


@dataclass
class CleanSeries:
    """A series with a strictly increasing time axis: raw row `rows[i]` is the sample at
    `t_ns[i]`. `kept` holds those rows where cleaning dropped or moved any, and is None
    where every raw row stayed in place (then no index array is held at all)."""

    raw: RawSeries
    t_ns: I64
    kept: I64 | None
    warnings: list[str] = field(default_factory=list)

    @property
    def rows(self) -> I64:
        """The raw row of each clean sample."""
        if self.kept is None:
            return np.arange(len(self.t_ns), dtype=np.int64)
        return self.kept

    @cached_property
    def median_rate(self) -> float:
        """The rate of the clean samples from their median period, in Hz (0 below two)."""
        return median_rate(self.t_ns)

    def values(self, i0: int, i1: int) -> npt.NDArray[np.float64]:
        """Values of clean samples i0..i1 as a (samples, fields) array."""
        if self.kept is None:
            return np.asarray(self.raw.values[i0:i1])
        rows = self.kept[i0:i1]
        if rows.size and (np.diff(rows) == 1).all():  # consecutive rows: a cheap slice
            return np.asarray(self.raw.values[rows[0] : rows[-1] + 1])
        return np.asarray(self.raw.values[rows])


def median_rate(t_ns: I64) -> float:
    """Rate of a series from its median sampling period, in Hz (0 with fewer than 2 samples)."""
    if len(t_ns) < 2:
        return 0.0
    period = float(np.median(np.diff(t_ns), overwrite_input=True))  # no copy of the diffs
    return 1e9 / period if period > 0 else 0.0


def _nan_rows(values: npt.NDArray[np.float64], chunk: int = CHUNK) -> npt.NDArray[np.bool_]:
    bad = np.zeros(values.shape[0], dtype=bool)
    for i in range(0, values.shape[0], chunk):
        bad[i : i + chunk] = ~np.isfinite(values[i : i + chunk]).all(axis=1)
    return bad


def _seconds(ns: int | np.integer) -> str:
    return f"{int(ns) / 1e9:.6f} s"


@dataclass
class _Steps:
    """What the steps between consecutive samples hold, found a chunk at a time."""

    first_back: int | None = None  # first i with t[i+1] - t[i] < -window
    forward: int = 0  # steps above the jump limit
    first_forward: int | None = None
    earlier: int = 0  # negative steps


def _steps(t: I64, window: int, jump: int) -> _Steps:
    found = _Steps()
    for s0 in range(0, len(t) - 1, CHUNK):
        step = np.diff(t[s0 : s0 + CHUNK + 1])
        back = np.flatnonzero(step < -window)
        if back.size and found.first_back is None:
            found.first_back = s0 + int(back[0])
        forward = np.flatnonzero(step > jump)
        if forward.size and found.first_forward is None:
            found.first_forward = s0 + int(forward[0])
        found.forward += forward.size
        found.earlier += int(np.count_nonzero(step < 0))
    return found


def _duplicates(t: I64) -> I64:
    """Indices i with t[i] == t[i - 1]."""
    parts = [
        np.flatnonzero(np.diff(t[s0 : s0 + CHUNK + 1]) == 0) + s0 + 1
        for s0 in range(0, len(t) - 1, CHUNK)
    ]
    return np.concatenate(parts) if parts else np.empty(0, np.int64)


def clean(series: RawSeries, policy: TimestampPolicy, path: str | Path) -> CleanSeries:
    """Apply `policy` to one series; raise SourceError naming the file when it rejects."""
    where = f"channel {series.channel} ({series.origin})"
    warnings: list[str] = []
    t = series.t_ns
    rows: I64 | None = None  # None: every raw row, in order
    if len(t) == 0:
        return CleanSeries(series, t, rows, warnings)

    bad = _nan_rows(series.values) if not series.categorical else None
    if bad is not None and bad.any():
        first = int(np.flatnonzero(bad)[0])
        message = (
            f"{where}: {_count(int(bad.sum()), 'sample')} with NaN or inf "
            f"(first at {_seconds(t[first])})"
        )
        if policy.nan == "reject":
            raise SourceError(path, message)
        warnings.append(f"{message}; dropped")
        rows, t = np.flatnonzero(~bad), t[~bad]
    del bad

    window = int(policy.reorder_window_s * 1e9)
    steps = _steps(t, window, int(policy.max_jump_s * 1e9))
    if steps.first_back is not None:
        i = steps.first_back
        raise SourceError(
            path,
            f"{where}: clock jumps back by {_seconds(t[i] - t[i + 1])} at sample {i + 1} "
            f"(from {_seconds(t[i])} to {_seconds(t[i + 1])}); a backward jump above "
            f"{policy.reorder_window_s} s is always rejected",
        )
    if steps.first_forward is not None:
        i = steps.first_forward
        message = (
            f"{where}: clock jumps forward by {_seconds(t[i + 1] - t[i])} at sample {i + 1} "
            f"(from {_seconds(t[i])}); limit {policy.max_jump_s} s"
        )
        if policy.clock_jump == "reject":
            raise SourceError(path, message)
        warnings.append(f"{message}; {steps.forward} jump(s) marked as gaps")

    if steps.earlier:
        message = f"{where}: {steps.earlier} samples are earlier than the sample before them"
        if policy.non_monotonic == "reject":
            raise SourceError(path, message)
        warnings.append(f"{message}; sorted")
        order = np.argsort(t, kind="stable")
        rows, t = (order if rows is None else rows[order]), t[order]

    dup = _duplicates(t)
    if dup.size:
        message = f"{where}: {dup.size} duplicate timestamps (first at {_seconds(t[dup[0]])})"
        if policy.duplicates == "reject":
            raise SourceError(path, message)
        warnings.append(f"{message}; kept the first of each")
        keep = np.ones(len(t), dtype=bool)
        keep[dup] = False
        rows, t = (np.flatnonzero(keep) if rows is None else rows[keep]), t[keep]
    return CleanSeries(series, t, rows, warnings)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"
