"""What the labelling UI draws, read from the normalised logs a window at a time.

- `SegmentWindow`: the samples of some channels over one segment with context before and
  after, read with `NormalizedLog.read_many(start, stop)` so only the blocks of that window
  are decoded, whatever the log's length; long windows are reduced to min/max pairs.
- `Overview`: one channel of a whole log reduced to at most `OVERVIEW_POINTS` buckets
  (min and max of each), computed once per log and kept.
- `RobotPath`: the robot's path in the plane, from odometry, else DGPS (east/north), else
  laid out along the travelled distance (or time) where neither gives a plane.

`LogViews` keeps the logs open (a few at a time) and caches overviews and paths. Paths and
overviews are computed on a log handle of their own, outside the lock that windowed reads
take, so a first look at a log never holds up another page's switch; `prewarm` computes
them for every log in the background once the first page has drawn (or `PREWARM_WAIT_S`
after the server started).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.normalized import NormalizedLog
from terrainlog.store import Store

__all__ = [
    "MAX_PLOT_POINTS",
    "OVERVIEW_POINTS",
    "LogViews",
    "Overview",
    "RobotPath",
    "SegmentWindow",
    "reduce_minmax",
    "strip_span",
]

F64 = npt.NDArray[np.float64]
MAX_PLOT_POINTS = 2000  # per series: a min/max pair per pixel of a ~1000 px plot
OVERVIEW_POINTS = 1500
PATH_POINTS = 2000
OPEN_LOGS = 8
KEEP_WINDOWS = 16
PREWARM_WAIT_S = 10.0  # `prewarm` waits at most this long for a page's first draw
PREWARM_THREAD = "label-prewarm"
PREFERRED = ("imu", "leg_accel", "wheels", "wrench", "taxels", "joints")


@dataclass(frozen=True)
class SegmentWindow:
    """Samples of `channels` from `first` to `stop` (clock indices); times in seconds since
    the log's first sample."""

    log_id: str
    first: int
    stop: int
    times_s: F64
    series: dict[str, tuple[list[str], F64]]  # channel -> (fields, values (fields, n))

    @property
    def sample_count(self) -> int:
        return self.stop - self.first


@dataclass(frozen=True)
class Overview:
    """A whole log's channel in at most OVERVIEW_POINTS x 2 points (bucket min, bucket max)."""

    channel: str
    field: str
    times_s: F64
    values: F64
    duration_s: float


@dataclass(frozen=True)
class RobotPath:
    """Positions (x, y) of clock samples `indices`, and where they came from."""

    source: str  # odometry | gnss | distance | time
    indices: npt.NDArray[np.int64]
    xy: F64

    def at(self, index: int | float) -> tuple[float, float]:
        """Position of clock sample `index` (linear between path points)."""
        x = float(np.interp(index, self.indices, self.xy[:, 0]))
        y = float(np.interp(index, self.indices, self.xy[:, 1]))
        return x, y


def reduce_minmax(times: F64, values: F64, points: int) -> tuple[F64, F64]:
    """(times, values (fields, n)) in at most `points` pairs of bucket min and max, the
    pair's times the bucket's first and last sample, so peaks survive the reduction."""
    n = values.shape[1]
    if n <= 2 * points:
        return times, values
    edges = np.linspace(0, n, points + 1).astype(np.int64)
    starts, ends = edges[:-1], edges[1:] - 1
    low = np.fmin.reduceat(values, starts, axis=1)  # fmin/fmax skip NaN
    high = np.fmax.reduceat(values, starts, axis=1)
    out_t = np.empty(2 * points)
    out_t[0::2], out_t[1::2] = times[starts], times[ends]
    out_v = np.empty((values.shape[0], 2 * points))
    out_v[:, 0::2], out_v[:, 1::2] = low, high
    return out_t, out_v


def strip_span(low: float, high: float, min_width: float) -> tuple[float, float]:
    """The span the whole-log strip marks for a segment from `low` to `high`: the segment,
    widened about its centre to at least `min_width` (so a short segment stays visible and
    clickable on a long strip)."""
    centre, half = (low + high) / 2, max(high - low, min_width) / 2
    return centre - half, centre + half


class LogViews:
    """Open logs, windowed reads, cached overviews and paths; safe to use from threads."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._logs = {r["log_id"]: r for r in store.logs_table().to_pylist()}
        self._open: OrderedDict[str, NormalizedLog] = OrderedDict()
        self._overviews: dict[tuple[str, str], Overview] = {}
        self._paths: dict[str, RobotPath] = {}
        self._windows: OrderedDict[tuple[object, ...], SegmentWindow] = OrderedDict()
        self._reading: dict[tuple[object, ...], threading.Event] = {}
        self._lock = threading.RLock()
        self._asked = threading.Event()  # a page asked for a path or overview (`prewarm`)

    def close(self) -> None:
        with self._lock:
            for log in self._open.values():
                log.__exit__(None, None, None)
            self._open.clear()

    def log(self, log_id: str) -> NormalizedLog:
        with self._lock:
            hit = self._open.get(log_id)
            if hit is not None:
                self._open.move_to_end(log_id)
                return hit
            row = self._log_row(log_id)
            opened = self.store.open_log(row)
            opened.__enter__()
            self._open[log_id] = opened
            while len(self._open) > OPEN_LOGS:
                _, oldest = self._open.popitem(last=False)
                oldest.__exit__(None, None, None)
            return opened

    def channels(self, log_id: str) -> list[str]:
        """Channels worth plotting, the usual proprioceptive ones first."""
        names = [c for c in self.log(log_id).channels if c != "source_label"]
        return sorted(names, key=lambda c: (PREFERRED.index(c) if c in PREFERRED else 99, c))

    def window(
        self, log_id: str, first: int, stop: int, channels: list[str], context: int = 0
    ) -> SegmentWindow:
        """Samples first-context .. stop+context of `channels`, reduced where long; the last
        `KEEP_WINDOWS` windows are kept (the UI reads the next segment's ahead of time)."""
        key = (log_id, first, stop, tuple(channels), context)
        while True:
            with self._lock:
                hit = self._windows.get(key)
                if hit is not None:
                    self._windows.move_to_end(key)
                    return hit
                reading = self._reading.get(key)
                if reading is None:
                    reading = self._reading[key] = threading.Event()
                    break
            reading.wait(timeout=30)  # another thread reads this window: take its result
        try:
            result = self._read_window(log_id, first, stop, channels, context)
            with self._lock:
                self._windows[key] = result
                while len(self._windows) > KEEP_WINDOWS:
                    self._windows.popitem(last=False)
        finally:
            with self._lock:
                self._reading.pop(key).set()
        return result

    def _read_window(
        self, log_id: str, first: int, stop: int, channels: list[str], context: int
    ) -> SegmentWindow:
        with self._lock:
            log = self.log(log_id)
            lo, hi = max(first - context, 0), min(stop + context, log.sample_count)
            wanted: dict[str, list[str] | None] = {c: None for c in channels if c in log.channels}
            read = log.read_many(wanted, lo, hi) if wanted else {}
            rate, start_ns = log.rate_hz, log.clock_start_ns
            first_ns = int(self._logs[log_id]["start_ns"])
        offset_s = (start_ns - first_ns) / 1e9
        times = offset_s + np.arange(lo, hi, dtype=np.float64) / rate
        series: dict[str, tuple[list[str], F64]] = {}
        reduced_times = times
        for channel, samples in read.items():
            values = samples.values.copy()
            values[:, ~samples.valid] = np.nan
            reduced_times, values = reduce_minmax(times, values, MAX_PLOT_POINTS // 2)
            series[channel] = (samples.fields, values)
        return SegmentWindow(log_id, lo, hi, reduced_times, series)

    def drop_caches(self) -> None:
        """Forget open logs, paths and overviews (as if each log were seen the first time)."""
        with self._lock:
            self.close()
            self._paths.clear()
            self._overviews.clear()
            self._windows.clear()

    def cached_path(self, log_id: str) -> RobotPath | None:
        with self._lock:
            return self._paths.get(log_id)

    def prewarm(self, log_ids: list[str]) -> threading.Thread:
        """Compute the path and the first channel's overview of `log_ids` in a background
        thread (errors are left for the request that needs them to report). It starts once
        a page has asked for a path or an overview (it drew its first segment), or after
        `PREWARM_WAIT_S`: on a big store the whole-log reads would otherwise share the
        CPU with the first draw."""

        def run() -> None:
            self._asked.wait(PREWARM_WAIT_S)
            for log_id in log_ids:
                try:
                    self.path(log_id)
                    channels = self.channels(log_id)
                    if channels:
                        self.overview(log_id, channels[0])
                except Exception:  # the page reports it when it asks for it
                    continue

        thread = threading.Thread(target=run, name=PREWARM_THREAD, daemon=True)
        thread.start()
        return thread

    def _note_asked(self) -> None:
        if threading.current_thread().name != PREWARM_THREAD:
            self._asked.set()

    def _own_handle(self, log_id: str) -> NormalizedLog:
        """A handle of the log for one computation, apart from the shared open ones."""
        opened = self.store.open_log(self._log_row(log_id))
        opened.__enter__()
        return opened

    def _log_row(self, log_id: str) -> dict[str, Any]:
        """The log's row of the logs table, read again for a log ingested since (a running
        server's queue takes in new logs)."""
        with self._lock:
            if log_id not in self._logs:
                self._logs = {r["log_id"]: r for r in self.store.logs_table().to_pylist()}
            row: dict[str, Any] = self._logs[log_id]
            return row

    def overview(self, log_id: str, channel: str) -> Overview:
        """The first field of `channel` over the whole log, reduced; cached."""
        self._note_asked()
        key = (log_id, channel)
        with self._lock:
            hit = self._overviews.get(key)
            if hit is not None:
                return hit
        log = self._own_handle(log_id)
        try:
            field = log.channels[channel].fields[0]
            samples = log.read(channel, [field])
            rate, count = log.rate_hz, log.sample_count
        finally:
            log.__exit__(None, None, None)
        times = np.arange(count, dtype=np.float64) / rate
        values = samples.values.copy()
        values[:, ~samples.valid] = np.nan
        t, v = reduce_minmax(times, values, OVERVIEW_POINTS)
        result = Overview(channel, field, t, v[0], count / rate)
        with self._lock:
            self._overviews[key] = result
        return result

    def path(self, log_id: str) -> RobotPath:
        """The robot's path through the log; cached."""
        self._note_asked()
        with self._lock:
            hit = self._paths.get(log_id)
            if hit is not None:
                return hit
        log = self._own_handle(log_id)
        try:
            result = _path(log)
        finally:
            log.__exit__(None, None, None)
        with self._lock:
            return self._paths.setdefault(log_id, result)


def _path(log: NormalizedLog) -> RobotPath:
    count = log.sample_count
    step = max(count // PATH_POINTS, 1)
    indices = np.arange(0, count, step, dtype=np.int64)
    for channel, fx, fy in (
        ("odometry", "position.x", "position.y"),
        ("gnss", "east", "north"),
    ):
        info = log.channels.get(channel)
        if info is None or fx not in info.fields or fy not in info.fields:
            continue
        xy = _sampled(log, channel, [fx, fy], indices)
        if xy is not None and np.ptp(xy[:, 0]) + np.ptp(xy[:, 1]) > 0.05:
            return RobotPath(channel, indices, xy)
    info = log.channels.get("travel")
    if info is not None and "distance" in info.fields:
        distance = _sampled(log, "travel", ["distance"], indices)
        if distance is not None:
            return RobotPath(
                "distance", indices, np.column_stack([distance[:, 0], 0 * distance[:, 0]])
            )
    seconds = indices / log.rate_hz
    return RobotPath("time", indices, np.column_stack([seconds * 0.1, 0 * seconds]))


def _sampled(
    log: NormalizedLog, channel: str, fields: list[str], indices: npt.NDArray[np.int64]
) -> F64 | None:
    """Fields of `channel` at `indices`, invalid samples filled from their neighbours; None
    when no sample is valid."""
    samples = log.read(channel, fields)
    values = samples.values[:, indices].T.copy()
    good = samples.valid[indices] & np.isfinite(values).all(axis=1)
    if not good.any():
        return None
    where = np.flatnonzero(good)
    for column in range(values.shape[1]):
        values[:, column] = np.interp(np.arange(len(indices)), where, values[where, column])
    return values
