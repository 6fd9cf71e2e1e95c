"""Resampling every channel onto one common clock.

The clock runs at the profile's rate, or by default at the rate of the fastest source channel
(as SherpaTT does). Continuous fields are interpolated linearly between the two neighbouring
source samples; categorical fields (source labels) take the previous sample. A clock sample is
invalid when it lies outside the channel's span or inside a gap: two consecutive source
samples further apart than the channel's gap limit are never interpolated across.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from terrainlog.ingest.timestamps import CHUNK, CleanSeries, median_rate

__all__ = ["Clock", "Resampler", "choose_clock", "median_rate"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Clock:
    """Sample k lies at start_ns + round(k * 1e9 / rate_hz)."""

    start_ns: int
    rate_hz: float
    count: int

    def offsets_ns(self, i0: int, i1: int) -> F64:
        """Times of samples i0..i1 relative to start_ns, in ns, as float64."""
        return np.round(np.arange(i0, i1, dtype=np.float64) * (1e9 / self.rate_hz))

    def times_ns(self, i0: int, i1: int) -> I64:
        return self.start_ns + self.offsets_ns(i0, i1).astype(np.int64)

    @property
    def duration_s(self) -> float:
        return (self.count - 1) / self.rate_hz if self.count else 0.0


def choose_clock(series: Sequence[CleanSeries], rate_hz: float | None) -> Clock:
    """The common clock spanning every channel, at `rate_hz` or the fastest channel's rate."""
    spans = [(int(s.t_ns[0]), int(s.t_ns[-1])) for s in series if len(s.t_ns)]
    if not spans:
        raise ValueError("no samples in any channel")
    if rate_hz is None:
        rate_hz = max(s.median_rate for s in series if not s.raw.categorical)
        rate_hz = float(f"{rate_hz:.6g}")
    if rate_hz <= 0:
        raise ValueError("cannot find a sampling rate: every channel has fewer than two samples")
    start = min(a for a, _ in spans)
    end = max(b for _, b in spans)
    count = int(np.floor((end - start) * rate_hz / 1e9 + 1e-9)) + 1
    return Clock(start_ns=start, rate_hz=rate_hz, count=count)


class Resampler:
    """Brings one clean series onto a clock, one block of clock samples at a time."""

    def __init__(self, series: CleanSeries, clock: Clock, max_gap_ns: float) -> None:
        self.series = series
        self.clock = clock
        self.max_gap_ns = max_gap_ns
        self.method = "previous" if series.raw.categorical else "linear"
        self._t = series.t_ns  # int64 ns; offsets from the clock start made per block
        self._start = clock.start_ns
        self._gap_after = _gaps_after(series.t_ns, max_gap_ns)  # between samples j and j+1
        self.valid_count = 0

    @property
    def gaps_ns(self) -> list[tuple[int, int]]:
        """Source intervals never interpolated across, as absolute (start, end) times."""
        j = np.flatnonzero(self._gap_after)
        t = self.series.t_ns
        return [(int(t[i]), int(t[i + 1])) for i in j]

    def block(self, i0: int, i1: int) -> tuple[F64, npt.NDArray[np.uint8]]:
        """Values (fields, samples) and validity of clock samples i0..i1."""
        width = len(self.series.raw.fields)
        tk = self.clock.offsets_ns(i0, i1)
        t, n = self._t, len(self._t)
        if n == 0:
            return np.full((width, len(tk)), np.nan), np.zeros(len(tk), np.uint8)
        # Searched in int64 ns: the offsets are whole numbers, so this finds what a search
        # of float offsets would, without a float copy of the log's times.
        tq_ns = tk.astype(np.int64) + self._start
        left = np.searchsorted(t, tq_ns, side="right") - 1
        inside = (left >= 0) & (tq_ns <= t[-1])
        left_c = np.clip(left, 0, max(n - 2, 0))
        on_sample = inside & (tq_ns == t[np.clip(left, 0, n - 1)])
        gap = self._gap_after[left_c] & ~on_sample if n > 1 else ~on_sample
        valid = inside & ~gap
        count = int(np.count_nonzero(valid))
        # Where every sample is valid (most blocks), slices instead of index arrays.
        idx: slice | npt.NDArray[np.intp] = slice(None)
        if count == len(tk):
            out, j, tq = np.empty((width, len(tk))), left, tk
        else:
            idx = np.flatnonzero(valid)
            out, j, tq = np.full((width, len(tk)), np.nan), left[idx], tk[idx]
        if count:
            lo, hi = int(j.min()), min(int(j.max()) + 2, n)
            vals = self.series.values(lo, hi)  # (samples, fields)
            jl = j - lo
            if self.method == "previous" or n == 1:
                out[:, idx] = vals[jl].T
            else:
                jr = np.minimum(jl + 1, hi - lo - 1)
                t0 = self._offsets(j)
                span = self._offsets(np.minimum(j + 1, n - 1)) - t0
                np.copyto(span, 1.0, where=span <= 0)
                before = vals[jl]
                mixed = vals[jr]
                mixed -= before
                mixed *= ((tq - t0) / span)[:, None]
                mixed += before  # a + (b - a) w: exact between equal values
                out[:, idx] = mixed.T
        self.valid_count += count
        return out, valid.astype(np.uint8)

    def _offsets(self, j: npt.NDArray[np.intp]) -> F64:
        """Times of source samples j from the clock start, in ns, as float64."""
        return (self._t[j] - self._start).astype(np.float64)


def _gaps_after(t_ns: I64, max_gap_ns: float) -> npt.NDArray[np.bool_]:
    """Whether source samples j and j+1 lie further apart than `max_gap_ns`, a chunk at a
    time (no log-long array of steps)."""
    out = np.empty(max(len(t_ns) - 1, 0), dtype=bool)
    for s0 in range(0, len(out), CHUNK):
        step = np.diff(t_ns[s0 : s0 + CHUNK + 1])
        np.greater(step, max_gap_ns, out=out[s0 : s0 + len(step)])
    return out
