"""The derived `travel` channel: distance, speed and, where DGPS gives the ground speed, slip."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from terrainlog.segment.detectors import SPAN, SegmentationError, slip, travel_steps_in_place
from terrainlog.segment.run import Signals, distance_of
from terrainlog.segment.spec import PatchSpec

__all__ = [
    "HIGH_SLIP",
    "TRAVEL_FIELDS",
    "TRAVEL_UNITS",
    "TravelDistance",
    "derive_travel",
    "travel_spans",
]

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]
HIGH_SLIP = 0.5  # SherpaTT labels |s| > 0.5 as high slip
TRAVEL_FIELDS = ["distance", "speed"]  # the travel channel without slip
TRAVEL_UNITS = ["m", "m/s"]


def _gradient_into(distance: F64, out: F64) -> None:
    """`np.gradient(distance)` (unit spacing, first-order edges) bit for bit, a span at a time
    into `out`, so no log-long temporaries."""
    n = len(distance)
    out[0] = distance[1] - distance[0]
    out[n - 1] = distance[n - 1] - distance[n - 2]
    for s0 in range(1, n - 1, SPAN):
        s1 = min(s0 + SPAN, n - 1)
        np.subtract(distance[s0 + 1 : s1 + 1], distance[s0 - 1 : s1 - 1], out=out[s0:s1])
        out[s0:s1] /= 2.0


def _rate_into(distance: F64, rate_hz: float, out: F64, span_s: float = 1.0) -> None:
    """Speed (m/s) from a cumulative distance, smoothed with a `span_s` moving average."""
    if len(distance) < 2:
        out[:] = 0.0
        return
    width = _smoothing_width(rate_hz, span_s)
    _gradient_into(distance, out)
    out *= rate_hz
    kernel = np.ones(min(width, len(out))) / min(width, len(out))
    out[:] = np.convolve(out, kernel, mode="same")


def _smoothing_width(rate_hz: float, span_s: float = 1.0) -> int:
    """The odd number of samples `_rate_into`'s moving average spans."""
    return max(1, round(span_s * rate_hz)) | 1


def _gradient_part(distance: F64, lo: int, hi: int) -> F64:
    """What `_gradient_into` writes for samples lo..hi, bit for bit, from those samples and
    their two neighbours alone."""
    n = len(distance)
    out = np.empty(hi - lo)
    a, b = max(lo, 1), min(hi, n - 1)  # the interior samples: central differences
    if b > a:
        np.subtract(distance[a + 1 : b + 1], distance[a - 1 : b - 1], out=out[a - lo : b - lo])
        out[a - lo : b - lo] /= 2.0
    if lo == 0:
        out[0] = distance[1] - distance[0]
    if hi == n:
        out[n - 1 - lo] = distance[n - 1] - distance[n - 2]
    return out


def _rate_span(distance: F64, rate_hz: float, s0: int, s1: int) -> F64:
    """`_rate_into`'s speed for samples s0..s1, bit for bit, from the samples around them.

    The moving average is numpy's `convolve(mode="same")` over a window reaching half the
    kernel past the span on each side (or to the log's edge): each output is then the same
    dot product of the same samples as in the log-long call, the edges' shortened ones
    included, as long as the window holds at least the kernel (numpy swaps shorter inputs)."""
    n = len(distance)
    if n < 2:
        return np.zeros(s1 - s0)
    width = _smoothing_width(rate_hz)
    if n <= width:
        lo, hi = 0, n
    else:
        half = width // 2
        lo, hi = max(0, s0 - half), min(n, s1 + half)
        if hi - lo < width:
            hi = min(n, lo + width)
            lo = max(0, hi - width)
    speed = _gradient_part(distance, lo, hi)
    speed *= rate_hz
    size = min(width, n)
    kernel = np.ones(size) / size
    smooth = np.asarray(np.convolve(speed, kernel, mode="same"), dtype=np.float64)
    return smooth[s0 - lo : s1 - lo]


class TravelDistance:
    """The travelled distance of a wheel patch spec, `distance_of`'s bit for bit, summed a
    span of clock samples at a time from the resampled wheel rows as ingest makes them, so
    that those rows are never kept for the whole log: the distance is the only log-long
    array (8 bytes a clock sample)."""

    def __init__(
        self, spec: PatchSpec, fields: list[str], sample_count: int, rate_hz: float
    ) -> None:
        wheels = [(f, 1.0, False) for f in spec.speed_fields]
        wheels += [(f, spec.wheel_radius_m, True) for f in spec.angular_fields]
        missing = [f for f, _, _ in wheels if f not in fields]
        if missing:
            have = ", ".join(fields) or "nothing"
            raise SegmentationError(
                f"a wheel patch needs field {missing[0]!r} of channel wheels, but the log "
                f"has: {have}"
            )
        self._rows = [(fields.index(f), radius, angular) for f, radius, angular in wheels]
        self.rate_hz = rate_hz
        self.distance = np.empty(sample_count)
        if sample_count:
            self.distance[0] = 0.0

    def _mean_speed(self, values: F64, count: int) -> F64:
        """`_mean_wheel_speed` of these samples: the same operations in the same order."""
        speed: F64 | None = None
        for row, radius, angular in self._rows:
            v = values[row]
            if speed is None:
                speed = v * radius if angular else np.array(v, dtype=np.float64)
            elif angular:
                speed += v * radius
            else:
                speed += v
        if speed is None:
            return np.zeros(count)
        speed /= len(self._rows)
        return speed

    def add(self, first: int, values: F64, valid: B) -> None:
        """The wheel rows (all of the channel's fields, by samples) and validity of clock
        samples first.., which must follow the samples added before."""
        count = len(valid)
        stop = min(first + count, len(self.distance) - 1)  # their steps reach distance[stop]
        if stop <= first:
            return
        steps = travel_steps_in_place(
            self._mean_speed(values, count)[: stop - first],
            np.asarray(valid[: stop - first], dtype=bool),
            self.rate_hz,
        )
        steps[0] += self.distance[first]  # the running sum carried over: cumsum's own order
        np.cumsum(steps, out=self.distance[first + 1 : stop + 1])


def travel_spans(distance: F64, rate_hz: float, span: int = SPAN) -> Iterator[tuple[int, F64, B]]:
    """The travel channel of a log without slip (`TRAVEL_FIELDS`), a span of clock samples
    at a time: (first sample, values (2, samples), validity), what `derive_travel` gives for
    those samples, bit for bit."""
    n = len(distance)
    for s0 in range(0, n, span):
        s1 = min(s0 + span, n)
        values = np.empty((2, s1 - s0))
        values[0] = distance[s0:s1]
        values[1] = _rate_span(distance, rate_hz, s0, s1)
        valid = np.isfinite(values[0])
        valid &= np.isfinite(values[1])
        yield s0, values, valid


def _wheels_of(spec: PatchSpec) -> list[tuple[str, str, float]]:
    wheels = [(f.rsplit(".", 1)[0], f, 1.0) for f in spec.speed_fields]
    return wheels + [(f.rsplit(".", 1)[0], f, spec.wheel_radius_m) for f in spec.angular_fields]


def derive_travel(
    signals: Signals, spec: PatchSpec
) -> tuple[list[str], list[str], F64, npt.NDArray[np.bool_]]:
    """Fields, units, (fields, samples) values and validity of the travel channel. The rows
    are filled in place into one array: the peak is that array and one row's temporaries."""
    gnss_fields = signals.fields("gnss")
    with_slip = spec.source == "wheels" and {"east", "north"} <= set(gnss_fields)
    wheels = _wheels_of(spec) if with_slip else []
    fields, units = ["distance", "speed"], ["m", "m/s"]
    for member, _name, _radius in wheels:
        fields += [f"{member}.slip", f"{member}.high_slip"]
        units += ["1", "1"]
    values = np.empty((len(fields), signals.sample_count))
    distance_of(signals, spec, out=values[0])
    _rate_into(values[0], signals.rate_hz, values[1])
    if with_slip:
        ground = np.empty(signals.sample_count)
        _rate_into(distance_of(signals, PatchSpec(source="gnss")), signals.rate_hz, ground)
        for k, (_member, name, radius) in enumerate(wheels):
            wheel, ok = signals.get("wheels", name)
            s = slip(np.where(ok, np.abs(wheel) * radius, np.nan), ground)
            values[2 + 2 * k] = s
            values[3 + 2 * k] = np.where(
                np.isfinite(s), (np.abs(s) > HIGH_SLIP).astype(float), np.nan
            )
    valid = np.isfinite(values[0])
    valid &= np.isfinite(values[1])
    return fields, units, values, valid
