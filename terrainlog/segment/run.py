"""Running a segmentation on one log: detector, ids, distances, source labels and purity."""

from __future__ import annotations

import fnmatch
import hashlib
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from terrainlog.segment.detectors import (
    SegmentationError,
    accel_sign_contacts,
    distance_patches,
    force_threshold_contacts,
    time_windows,
    travelled_distance_in_place,
)
from terrainlog.segment.spec import ContactSpec, PatchSpec, SegmentSpec, WindowSpec, canonical_json

__all__ = [
    "SegmentRow",
    "Signals",
    "distance_of",
    "same_travel",
    "segment_id",
    "segment_id_of",
    "segment_log",
]

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]


class Signals(Protocol):
    """What a segmentation reads: clock-sample arrays of one log."""

    rate_hz: float
    sample_count: int
    clock_start_ns: int

    def fields(self, channel: str) -> list[str]: ...

    def get(self, channel: str, field: str) -> tuple[F64, B]: ...


@dataclass
class SegmentRow:
    segment_id: str
    log_id: str
    kind: str
    member: str
    start_index: int
    end_index: int
    start_ns: int
    end_ns: int
    start_m: float | None
    end_m: float | None
    sample_count: int
    params: str
    label: str | None
    purity: float | None

    def as_row(self) -> dict[str, Any]:
        return dict(vars(self))  # dataclasses.asdict deep-copies, which costs here

    def into_row(self) -> dict[str, Any]:
        """The row as a dict without a copy: the object's own attribute dict (key-shared,
        two thirds the size of `as_row`'s), for a caller that drops the SegmentRow."""
        return vars(self)


def segment_id(log_id: str, spec: SegmentSpec, member: str, start: int, end: int) -> str:
    """Same log, kind, parameters and bounds: same id."""
    return segment_id_of(log_id, canonical_json(spec), member, start, end)


def segment_id_of(log_id: str, params: str, member: str, start: int, end: int) -> str:
    """`segment_id` from a segmentation's stored parameters (its canonical JSON)."""
    text = f"terrainlog-segment-1|{log_id}|{params}|{member}|{start}|{end}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _need(signals: Signals, channel: str, field: str, why: str) -> tuple[F64, B]:
    if field not in signals.fields(channel):
        have = ", ".join(signals.fields(channel)) or "nothing"
        raise SegmentationError(
            f"{why} needs field {field!r} of channel {channel}, but the log has: {have}"
        )
    return signals.get(channel, field)


def distance_of(signals: Signals, spec: PatchSpec, out: F64 | None = None) -> F64:
    """Cumulative travelled distance on the clock, per the patch spec's source; written into
    `out` (one float per clock sample) where given. Wheel speeds are averaged in place, so
    the peak is the distance, one speed and a mask, whatever the number of wheels."""
    if spec.source == "gnss":
        east, ok_e = _need(signals, "gnss", "east", "a gnss patch")
        north, ok_n = _need(signals, "gnss", "north", "a gnss patch")
        ok = ok_e & ok_n
        step = np.hypot(np.diff(east), np.diff(north))
        step[~(ok[1:] & ok[:-1]) | ~np.isfinite(step)] = 0.0
        distance = np.empty(len(step) + 1) if out is None else out
        distance[0] = 0.0
        np.cumsum(step, out=distance[1:])
        return distance
    speed, valid = _mean_wheel_speed(signals, spec)
    return travelled_distance_in_place(speed, valid, signals.rate_hz, out)


def _mean_wheel_speed(signals: Signals, spec: PatchSpec) -> tuple[F64, B]:
    """The mean of the patch spec's wheel speeds (m/s) and where all of them are valid,
    summed in place: bit for bit `np.mean` of their stack, without the stack."""
    wheels = [(f, 1.0, False) for f in spec.speed_fields]
    wheels += [(f, spec.wheel_radius_m, True) for f in spec.angular_fields]
    speed: F64 | None = None
    valid = np.ones(signals.sample_count, dtype=bool)
    for field, radius, angular in wheels:
        v, ok = _need(signals, "wheels", field, "a wheel patch")
        valid &= ok
        if speed is None:
            speed = v * radius if angular else np.array(v, dtype=np.float64)  # d = omega R dt
        elif angular:
            speed += v * radius
        else:
            speed += v
    if speed is None:  # no fields (globs that matched none): no travel, as the mean of none
        return np.zeros(signals.sample_count), valid
    speed /= len(wheels)
    return speed, valid


def _intervals(
    signals: Signals, spec: SegmentSpec, distance: F64 | None
) -> list[tuple[str, npt.NDArray[np.int64]]]:
    n = signals.sample_count
    if isinstance(spec, WindowSpec):
        return [("", time_windows(n, signals.rate_hz, spec.length_s, spec.stride_s))]
    if isinstance(spec, PatchSpec):
        if distance is None:
            distance = distance_of(signals, spec)
        return [("", distance_patches(distance, spec.length_m))]
    return _contacts(signals, spec)


def same_travel(a: PatchSpec, b: PatchSpec) -> bool:
    """Whether two patch specs measure the same distance (they may cut it differently)."""
    return (a.source, a.speed_fields, a.angular_fields, a.wheel_radius_m) == (
        b.source,
        b.speed_fields,
        b.angular_fields,
        b.wheel_radius_m,
    )


def _contacts(signals: Signals, spec: ContactSpec) -> list[tuple[str, npt.NDArray[np.int64]]]:
    """Per member (leg, foot): the detector on its field, or on the sum of the fields a glob
    such as `normal_*` matches (SAIL-R's steps come from the sum of a foot's taxels)."""
    members: dict[str, list[str]] = {}
    for name in signals.fields(spec.channel):
        member, _, rest = name.partition(".")
        if rest and fnmatch.fnmatchcase(rest, spec.field):
            members.setdefault(member, []).append(name)
    if not members:
        have = ", ".join(signals.fields(spec.channel)) or "nothing"
        raise SegmentationError(
            f"contact rule {spec.rule} needs fields '<leg>.{spec.field}' of channel "
            f"{spec.channel}, but the log has: {have}"
        )
    out = []
    for member, names in members.items():
        parts = [signals.get(spec.channel, n) for n in names]
        valid = np.logical_and.reduce([ok for _, ok in parts])
        values = np.where(valid, np.sum([v for v, _ in parts], axis=0), 0.0)
        if spec.rule == "accel_sign":
            iv = accel_sign_contacts(values, spec.window, spec.savgol_window, spec.savgol_order)
        else:
            iv = force_threshold_contacts(values, spec.high, spec.low)
        out.append((member, iv))
    return out


def segment_log(
    signals: Signals,
    spec: SegmentSpec,
    log_id: str,
    *,
    distance: F64 | None = None,
    distance_spec: PatchSpec | None = None,
    label_codes: F64 | None = None,
    label_names: list[str] | None = None,
    terrain: str | None = None,
) -> list[SegmentRow]:
    """All segments of one log for one spec, with distances and source labels.

    `distance` (the travel channel's) gives the segments' start_m and end_m; a patch spec
    cuts on it when it was derived with `distance_spec` and that measures distance as `spec`
    does (`same_travel`), otherwise the patch spec computes its own."""
    patch_distance = None
    if isinstance(spec, PatchSpec):
        known = distance_spec is not None and same_travel(distance_spec, spec)
        patch_distance = distance if known else None
        if distance is None:
            distance = patch_distance = distance_of(signals, spec)
    params = canonical_json(spec)
    rows = []
    for member, intervals in _intervals(signals, spec, patch_distance):
        starts, ends = intervals[:, 0], intervals[:, 1]
        start_ns, end_ns = _clock_times(signals, starts), _clock_times(signals, ends - 1)
        start_m = None if distance is None else distance[starts].tolist()
        end_m = None if distance is None else distance[ends - 1].tolist()
        labels = _labels(intervals, label_codes, label_names or [], terrain)
        for k, (start, end) in enumerate(intervals.tolist()):
            label, purity = labels[k]
            rows.append(
                SegmentRow(
                    segment_id=segment_id_of(log_id, params, member, start, end),
                    log_id=log_id,
                    kind=spec.kind,
                    member=member,
                    start_index=start,
                    end_index=end,
                    start_ns=start_ns[k],
                    end_ns=end_ns[k],
                    start_m=None if start_m is None else start_m[k],
                    end_m=None if end_m is None else end_m[k],
                    sample_count=end - start,
                    params=params,
                    label=label,
                    purity=purity,
                )
            )
    return rows


def _clock_times(signals: Signals, index: npt.NDArray[np.int64]) -> list[int]:
    """Clock times (ns) of sample indices: per index, what the log-long clock array holds
    (`clock_start_ns + round(i * period)`), without building that array."""
    offsets = np.round(index.astype(np.float64) * (1e9 / signals.rate_hz)).astype(np.int64)
    return [signals.clock_start_ns + int(o) for o in offsets.tolist()]


def _labels(
    intervals: npt.NDArray[np.int64], codes: F64 | None, names: list[str], terrain: str | None
) -> list[tuple[str | None, float | None]]:
    """Each segment's most common source label and the share of its samples that carry it,
    for every (start, end) row of `intervals` at once: each label's samples
    counted by differences of one running count per label (the first label of the most
    samples wins, as `np.argmax` of a `np.bincount` picks it)."""
    if codes is None:
        return [(terrain, 1.0) if terrain else (None, None)] * len(intervals)
    if len(intervals) == 0:
        return []
    starts, ends = intervals[:, 0], intervals[:, 1]
    part = np.nan_to_num(codes, nan=-1.0).astype(np.int64) + 1  # 0: unlabelled
    lo, hi = int(starts.min()), int(ends.max())
    part = part[lo:hi]
    width = max(len(names) + 1, int(part.max()) + 1 if len(part) else 0)
    counts = np.zeros((len(intervals), width), dtype=np.int64)
    running = np.zeros(len(part) + 1, dtype=np.int64)
    for code in range(width):
        np.cumsum(part == code, out=running[1:])
        counts[:, code] = running[ends - lo] - running[starts - lo]
    best = np.argmax(counts, axis=1)
    purity = (counts[np.arange(len(intervals)), best] / np.maximum(ends - starts, 1)).tolist()
    return [
        (names[b - 1], p) if b else (None, None)  # 0: mostly unlabelled rows
        for b, p in zip(best.tolist(), purity, strict=True)
    ]
