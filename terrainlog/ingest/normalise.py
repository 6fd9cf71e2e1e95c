"""From raw series to a normalised MCAP file: clean, check, resample, write in blocks."""

from __future__ import annotations

import ctypes
import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from fnmatch import fnmatchcase
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import terrainlog
from terrainlog.errors import SourceError
from terrainlog.ingest.readers.base import ReadResult
from terrainlog.ingest.resample import Clock, Resampler, choose_clock
from terrainlog.ingest.timestamps import CleanSeries, clean
from terrainlog.normalized.format import FORMAT_VERSION, META_LOG, META_RESAMPLE, META_SOURCE
from terrainlog.normalized.writer import ChannelLayout, NormalizedWriter
from terrainlog.profiles import ChannelSpec, Profile
from terrainlog.profiles.model import TIME_UNITS
from terrainlog.segment import (
    ArraySignals,
    PatchSpec,
    SegmentationError,
    SegmentSpec,
    needed_channels,
    segment_log,
)
from terrainlog.segment.run import same_travel
from terrainlog.segment.travel import (
    TRAVEL_FIELDS,
    TRAVEL_UNITS,
    TravelDistance,
    derive_travel,
    travel_spans,
)

__all__ = ["ChannelStats", "NormalisedLog", "normalise"]

RESAMPLE_BLOCKS = 64  # blocks resampled per numpy pass
GRAVITY_RANGE = (3.0, 30.0)  # m/s^2: plausible median |a| of a body IMU that measures gravity


@dataclass
class ChannelStats:
    channel: str
    fields: int
    source_samples: int
    valid_samples: int
    gaps: int


@dataclass
class NormalisedLog:
    clock: Clock
    channels: list[ChannelStats]
    warnings: list[str] = field(default_factory=list)
    segments: list[dict[str, Any]] = field(default_factory=list)


def _max_gap_ns(series: CleanSeries, profile: Profile, clock_rate: float) -> float:
    spec = profile.channels.get(series.raw.channel)
    if spec is not None and spec.max_gap_s is not None:
        return spec.max_gap_s * 1e9
    if profile.max_gap_s is not None:
        return profile.max_gap_s * 1e9
    rate = series.median_rate or clock_rate
    return profile.gap_periods * 1e9 / rate


def _check_gravity(series: CleanSeries, profile: Profile, path: Path) -> None:
    names = [f"linear_acceleration.{a}" for a in "xyz"]
    if not profile.gravity_check or series.raw.channel != "imu":
        return
    if not all(n in series.raw.fields for n in names) or len(series.t_ns) == 0:
        return
    cols = [series.raw.fields.index(n) for n in names]
    step = max(1, min(len(series.t_ns), 200_000) // 100_000)
    sample = series.values(0, min(len(series.t_ns), 200_000))[::step][:, cols]  # bounded
    norm = float(np.median(np.linalg.norm(sample, axis=1)))
    low, high = GRAVITY_RANGE
    if not low <= norm <= high:
        unit = profile.channels["imu"].fields[0].unit if profile.channels.get("imu") else "?"
        raise SourceError(
            path,
            f"channel imu: the median acceleration magnitude is {norm:.3g} m/s^2, but an IMU "
            f"that measures gravity reads about 9.81; check the unit of "
            f"linear_acceleration (the profile says {unit!r}), or set checks.gravity: false",
        )


def _check_not_negative(series: CleanSeries, path: Path) -> None:
    if series.t_ns[0] < 0:
        raise SourceError(
            path,
            f"channel {series.raw.channel} ({series.raw.origin}): times start at "
            f"{series.t_ns[0] / 1e9:g} s, a negative time; times must be 0 or later "
            "(since the Unix epoch or since the recording started)",
        )


def _without_single_samples(
    cleaned: list[CleanSeries], profile: Profile, path: Path, warnings: list[str]
) -> list[CleanSeries]:
    """A channel with one source sample beside longer ones (a one-row file) has no rate and
    would be valid at one clock sample: skipped with a warning, an error when required."""
    longest = max(len(s.t_ns) for s in cleaned)
    kept = []
    for series in cleaned:
        if len(series.t_ns) == 1 and longest > 1 and not series.raw.categorical:
            problem = (
                f"channel {series.raw.channel} ({series.raw.origin}): a single source sample, "
                f"beside channels with {longest}; its rate cannot be measured"
            )
            spec = profile.channels.get(series.raw.channel)
            if spec is not None and spec.required:
                raise SourceError(path, problem)
            warnings.append(problem + "; skipped")
            continue
        kept.append(series)
    return kept


IMPLAUSIBLE = 1e15  # |value| in SI units beyond any robot's quantity (1e300 is a wrong cell)


def _check_overlap(cleaned: list[CleanSeries], path: Path) -> None:
    """The source files of one log must share some time: an IMU file and a wheel file that do
    not overlap (two recordings paired by name) would make one long log of two halves, each
    channel invalid where the other is valid."""
    spans: dict[str, tuple[int, int]] = {}
    for series in cleaned:
        if series.raw.categorical or len(series.t_ns) == 0:
            continue
        first, last = int(series.t_ns[0]), int(series.t_ns[-1])
        low, high = spans.get(series.raw.origin, (first, last))
        spans[series.raw.origin] = (min(low, first), max(high, last))
    if len(spans) < 2:
        return
    start = max(low for low, _ in spans.values())
    end = min(high for _, high in spans.values())
    if start <= end:
        return
    ranges = "; ".join(
        f"{origin} {low / 1e9:.6g}-{high / 1e9:.6g} s" for origin, (low, high) in spans.items()
    )
    raise SourceError(
        path,
        f"its sources share no time ({ranges}): they are not one recording; check that the "
        "files paired into this log belong together, and their time columns and units",
    )


def _track_magnitude(
    largest: dict[str, npt.NDArray[np.float64]], name: str, values: npt.NDArray[np.float64]
) -> None:
    if values.size == 0:
        return
    top = np.nan_to_num(np.fmax.reduce(np.abs(values), axis=1), nan=0.0)  # NaN: invalid
    largest[name] = top if name not in largest else np.maximum(largest[name], top)


def _implausible(
    largest: dict[str, npt.NDArray[np.float64]],
    layouts: dict[str, ChannelLayout],
    categorical: set[str],
) -> list[str]:
    """A warning per field whose values reach magnitudes no physical quantity of a robot
    has in SI units (such as 1e300): most often a wrong column, unit or scale."""
    out = []
    for name, top in largest.items():
        if name in categorical:
            continue
        layout = layouts[name]
        for field_name, unit, value in zip(layout.fields, layout.units, top, strict=False):
            if value > IMPLAUSIBLE:
                out.append(
                    f"channel {name}: field {field_name} reaches {value:.3g} {unit}, an "
                    f"implausible magnitude (over {IMPLAUSIBLE:g}); check its column, unit "
                    "and scale in the profile"
                )
    return out


def _check_rate(series: CleanSeries, clock_hz: float, profile: Profile, path: Path) -> None:
    """A source rate implausible for its channel, or far from the clock, fails the log: most
    often a wrong time unit, which scales the rate by 1000."""
    spec = profile.channels.get(series.raw.channel)
    rate = series.median_rate
    if spec is None or series.raw.categorical or rate <= 0:
        return
    key = f"channels.{spec.name}"
    low, high = spec.rate_range_hz
    if not low <= rate <= high:
        problem = (
            f"measured rate {rate:.6g} Hz is outside the {low:g}-{high:g} Hz plausible for "
            f"channel {spec.name} ({key}.rate_range_hz)"
        )
    else:
        ratio = clock_hz / rate
        factor = max(ratio, 1 / ratio)
        if factor <= spec.max_rate_ratio:
            return
        problem = (
            f"measured rate {rate:.6g} Hz, but the clock runs at {clock_hz:.6g} Hz: it would "
            f"{'upsample' if ratio > 1 else 'decimate'} the channel {factor:.4g}x, more than "
            f"the {spec.max_rate_ratio:g}x allowed ({key}.max_rate_ratio)"
        )
    raise SourceError(
        path,
        f"channel {spec.name} ({series.raw.origin}): {problem}; {_unit_hint(spec, rate, profile)}",
    )


UNIT_NAMES = {"s": "seconds", "ms": "milliseconds", "us": "microseconds", "ns": "nanoseconds"}


def _unit_hint(spec: ChannelSpec, rate: float, profile: Profile) -> str:
    """Which time unit would give a plausible rate, where the source has a declared unit."""
    if spec.file is None or spec.file not in profile.csv_files:
        return "check the message stamps (stamp: header or log) and the profile's rate_hz"
    unit = profile.csv_files[spec.file].time_unit
    where = f"csv.files.{spec.file}.time.unit"
    if unit not in UNIT_NAMES:
        return f"check the time column ({where} is {unit})"
    low, high = spec.rate_range_hz
    options = []
    for other, name in UNIT_NAMES.items():
        true_rate = rate * TIME_UNITS[unit] / TIME_UNITS[other]
        if other != unit and low <= true_rate <= high:
            options.append(f"if it holds {name}, the rate is {true_rate:.6g} Hz")
    if not options:
        return f"check the time column's unit ({where} is {unit!r})"
    return f"the time column is read as {UNIT_NAMES[unit]} ({where}: {unit}); " + "; ".join(options)


def normalise(
    read: ReadResult,
    profile: Profile,
    path: Path,
    out: Path,
    *,
    source_meta: dict[str, str],
    log_meta: dict[str, str],
    viewer_topics: bool = False,
) -> NormalisedLog:
    """Write one normalised MCAP file from the raw series of a log. The series are consumed:
    `read.series` is empty on return (take what you need of them before)."""
    warnings = list(read.warnings)
    cleaned: list[CleanSeries] = []
    for raw in read.series:
        series = clean(raw, profile.timestamps, path)
        warnings.extend(series.warnings)
        if len(series.t_ns) == 0:
            spec = profile.channels.get(raw.channel)
            if spec is not None and spec.required:
                raise SourceError(path, f"channel {raw.channel}: no usable samples")
            warnings.append(f"channel {raw.channel} ({raw.origin}): no usable samples; skipped")
            continue
        _check_gravity(series, profile, path)
        _check_not_negative(series, path)
        cleaned.append(series)
    if not cleaned:
        raise SourceError(path, "no channel has any usable sample")
    cleaned = _without_single_samples(cleaned, profile, path, warnings)
    if profile.format == "csv":  # a bag is one recording; a CSV log pairs files by name
        _check_overlap(cleaned, path)
    try:
        clock = choose_clock(cleaned, profile.rate_hz)
    except ValueError as exc:
        raise SourceError(path, str(exc)) from exc
    if clock.start_ns < 0:
        raise SourceError(
            path, f"times start before 1970 ({clock.start_ns} ns): times must be 0 or later"
        )
    for series in cleaned:
        _check_rate(series, clock.rate_hz, profile, path)

    order = [c for c in profile.channels if any(s.raw.channel == c for s in cleaned)]
    if any(s.raw.channel == "source_label" for s in cleaned):
        order.append("source_label")
    parts = {
        c: [
            Resampler(s, clock, _max_gap_ns(s, profile, clock.rate_hz))
            for s in cleaned
            if s.raw.channel == c
        ]
        for c in order
    }
    layouts = [
        ChannelLayout(
            c,
            [f for r in rs for f in r.series.raw.fields],
            [u for r in rs for u in r.series.raw.units],
            rs[0].method,
        )
        for c, rs in parts.items()
    ]
    block = max(1, round(clock.rate_hz))
    valid_counts = dict.fromkeys(order, 0)
    fields_of = {lay.name: lay.fields for lay in layouts}
    specs = _resolved_specs(profile.segments, fields_of.get("wheels", []))
    travel = _streamed_travel(specs, fields_of, clock)
    capture = _captured_channels(specs, travel) & set(order)
    # Only the rows segmentation reads, filled in place (no list of pieces to concatenate).
    kept = {c: _captured_rows(specs, c, fields_of[c]) for c in capture}
    captured = {
        c: (np.empty((len(rows), clock.count)), np.empty(clock.count, dtype=bool))
        for c, rows in kept.items()
    }
    largest: dict[
        str, npt.NDArray[np.float64]
    ] = {}  # per channel, the largest |value| of each field
    with NormalizedWriter(
        out,
        clock_start_ns=clock.start_ns,
        rate_hz=clock.rate_hz,
        layouts=layouts,
        profile_text=profile.text,
        viewer_topics=viewer_topics,
    ) as writer:
        span = block * RESAMPLE_BLOCKS  # resample many blocks at once, write them one by one
        for c0 in range(0, clock.count, span):
            c1 = min(c0 + span, clock.count)
            for name, resamplers in parts.items():
                pieces = [r.block(c0, c1) for r in resamplers]
                values = np.concatenate([p[0] for p in pieces], axis=0)
                valid = np.logical_and.reduce([p[1].astype(bool) for p in pieces])
                valid_counts[name] += int(valid.sum())
                _track_magnitude(largest, name, values)
                writer.add_blocks(name, c0, values, valid.astype(np.uint8), block)
                if name in captured:
                    captured[name][0][:, c0:c1] = values[kept[name]]
                    captured[name][1][c0:c1] = valid
                if travel is not None and name == "wheels":
                    travel.add(c0, values, valid)
        signals = ArraySignals(
            clock.rate_hz,
            clock.count,
            clock.start_ns,
            {
                name: ([writer.layouts[name].fields[i] for i in kept[name]], *arrays)
                for name, arrays in captured.items()
            },
        )
        categorical = {s.raw.channel for s in cleaned if s.raw.categorical}
        warnings.extend(_implausible(largest, writer.layouts, categorical))
        labels = {s.raw.channel: s.raw.labels for s in cleaned if s.raw.categorical}
        stats = [
            ChannelStats(
                channel=name,
                fields=sum(len(r.series.raw.fields) for r in rs),
                source_samples=sum(len(r.series.t_ns) for r in rs),
                valid_samples=valid_counts[name],
                gaps=sum(len(r.gaps_ns) for r in rs),
            )
            for name, rs in parts.items()
        ]
        methods = {n: rs[0].method for n, rs in parts.items()}
        max_gaps = {n: rs[0].max_gap_ns / 1e9 for n, rs in parts.items()}
        gaps = {n: [g for r in rs for g in r.gaps_ns] for n, rs in parts.items()}
        # The source series are written out: free them before segmentation needs memory.
        del parts, cleaned, series, raw
        read.series.clear()
        big = clock.count * sum(len(lay.fields) for lay in layouts) * 8 >= TRIM_AFTER_BYTES
        if big:
            _return_freed_memory()
        segments, travel_valid = _segment(
            writer,
            signals=signals,
            specs=specs,
            travel=travel,
            log_meta=log_meta,
            labels=labels,
            warnings=warnings,
        )
        if travel_valid is not None:
            valid_counts["travel"] = travel_valid
            methods["travel"] = "derived"
            fields_ = writer.layouts["travel"].fields
            stats.append(ChannelStats("travel", len(fields_), 0, travel_valid, 0))
        # Segmentation is done: free the captured rows and the travel channel (written out)
        # before the segments are encoded and the file is finished.
        signals.channels.clear()
        del travel
        if big:
            _return_freed_memory()
        writer.add_segments(segments)
        writer.metadata[META_LOG] = {
            **log_meta,
            "format_version": FORMAT_VERSION,
            "terrainlog_version": terrainlog.__version__,
            "profile": profile.name,
            "profile_sha256": profile.sha256,
            "robot": profile.robot,
            "label_names": json.dumps(labels),
        }
        writer.metadata[META_SOURCE] = source_meta
        writer.metadata[META_RESAMPLE] = {
            "clock_start_ns": json.dumps(clock.start_ns),
            "rate_hz": json.dumps(clock.rate_hz),
            "rate_source": json.dumps("profile" if profile.rate_hz else "fastest channel"),
            "sample_count": json.dumps(clock.count),
            "block_samples": json.dumps(block),
            "method": json.dumps(methods),
            "max_gap_s": json.dumps(max_gaps),
            "gaps_ns": json.dumps(gaps),
            "valid_samples": json.dumps(valid_counts),
            "timestamp_policy": json.dumps(vars(profile.timestamps)),
        }
    if big:
        _return_freed_memory()  # the segments' messages and the writer's chunks
    return NormalisedLog(clock=clock, channels=stats, warnings=warnings, segments=segments)


@cache
def _malloc_trim() -> Callable[[int], int] | None:
    """glibc's `malloc_trim`, or None on another C library."""
    try:
        trim: Callable[[int], int] = ctypes.CDLL(None).malloc_trim
    except (AttributeError, OSError):
        return None
    return trim


# Logs whose resampled values are smaller than this free too little for a heap trim (which
# walks the whole heap: on BorealTC's 72 short runs, 1-2% of the ingest) to be worth it.
TRIM_AFTER_BYTES = 16 << 20


def _return_freed_memory() -> None:
    """Hand the C heap's free pages back to the system. numpy arrays freed below glibc's
    (self-raising) mmap threshold stay in the heap and count in the peak RSS of what follows:
    on a 64x log, 10-20 MB of the series and of segmentation's arrays."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def _resolved_specs(specs: tuple[SegmentSpec, ...], wheel_fields: list[str]) -> list[SegmentSpec]:
    """Wheel patches whose fields are globs (`*.angular_speed`, as in ros2-generic) name the
    wheels fields of this log; one whose globs match nothing on a log without wheels is left
    out, since a generic profile cannot know whether a robot has wheels."""
    out: list[SegmentSpec] = []
    for spec in specs:
        if isinstance(spec, PatchSpec) and _has_glob(spec.speed_fields + spec.angular_fields):
            speed = _matching(spec.speed_fields, wheel_fields)
            angular = _matching(spec.angular_fields, wheel_fields)
            if not wheel_fields and not speed and not angular:
                continue
            out.append(replace(spec, speed_fields=speed, angular_fields=angular))
        else:
            out.append(spec)
    return out


def _has_glob(names: tuple[str, ...]) -> bool:
    return any(c in name for name in names for c in "*?[")


def _matching(patterns: tuple[str, ...], fields: list[str]) -> tuple[str, ...]:
    return tuple(f for p in patterns for f in fields if fnmatchcase(f, p))


def _captured_rows(specs: list[SegmentSpec], channel: str, fields: list[str]) -> list[int]:
    """The rows of `channel` that segmentation reads: of wheels, the fields the patch specs
    name; all rows of any other channel, or of wheels when the specs name none of its
    fields."""
    if channel != "wheels":
        return list(range(len(fields)))
    named = {f for spec in specs if isinstance(spec, PatchSpec) for f in _wheel_fields(spec)}
    rows = [i for i, f in enumerate(fields) if f in named]
    return rows or list(range(len(fields)))


def _wheel_fields(spec: PatchSpec) -> tuple[str, ...]:
    return spec.speed_fields + spec.angular_fields


def _travel_patch(specs: list[SegmentSpec]) -> PatchSpec | None:
    """The patch spec whose distance makes the travel channel: the first."""
    return next((s for s in specs if isinstance(s, PatchSpec)), None)


def _streamed_travel(
    specs: list[SegmentSpec], fields_of: dict[str, list[str]], clock: Clock
) -> TravelDistance | None:
    """The travel distance summed as the wheel rows are resampled, where the travel channel
    needs nothing else: a wheel patch whose fields the log has, and no DGPS for slip.
    None otherwise: segmentation then captures the rows and derives the channel after."""
    patch = _travel_patch(specs)
    if patch is None or patch.source != "wheels" or "wheels" not in fields_of:
        return None
    if {"east", "north"} <= set(fields_of.get("gnss", [])):
        return None
    try:
        return TravelDistance(patch, fields_of["wheels"], clock.count, clock.rate_hz)
    except SegmentationError:
        return None  # the captured path words the warning


def _captured_channels(specs: list[SegmentSpec], travel: TravelDistance | None) -> set[str]:
    """Channels the default segmentations (and their labels) read. Patches cut on the
    streamed travel distance read none."""
    patch = _travel_patch(specs)
    needed = {"source_label"}
    for spec in specs:
        if isinstance(spec, PatchSpec):
            if travel is not None and patch is not None and same_travel(spec, patch):
                continue
            needed.add("gnss")  # for slip
        needed |= needed_channels(spec)
    return needed


def _segment(
    writer: NormalizedWriter,
    *,
    signals: ArraySignals,
    specs: list[SegmentSpec],
    travel: TravelDistance | None,
    log_meta: dict[str, str],
    labels: dict[str, list[str]],
    warnings: list[str],
) -> tuple[list[dict[str, Any]], int | None]:
    """Write the travel channel and run the default segmentations: the segment rows (the
    caller writes them, `writer.add_segments`, once it has freed the signals) and the travel
    channel's valid sample count (None without one)."""
    patch = _travel_patch(specs)
    distance, travel_valid = None, None
    if travel is not None:
        distance, travel_valid = travel.distance, _write_travel(writer, travel, signals.rate_hz)
    elif patch is not None:
        try:
            fields, units, values, valid = derive_travel(signals, patch)
        except SegmentationError as exc:
            warnings.append(f"no travel channel: {exc}")
        else:
            writer.add_channel(ChannelLayout("travel", fields, units, "derived"))
            step = max(1, round(signals.rate_hz))
            writer.add_blocks("travel", 0, values, valid.astype(np.uint8), step)
            distance, travel_valid = values[0], int(valid.sum())
    codes = None
    if "source_label" in signals.channels:
        codes = np.where(
            signals.channels["source_label"][2], signals.channels["source_label"][1][0], np.nan
        )
    rows: list[dict[str, Any]] = []
    for spec in specs:
        try:
            found = segment_log(
                signals,
                spec,
                log_meta["log_id"],
                distance=distance,
                distance_spec=patch if distance is not None else None,
                label_codes=codes,
                label_names=labels.get("source_label"),
                terrain=log_meta.get("terrain") or None,
            )
        except SegmentationError as exc:
            warnings.append(f"no {spec.kind} segments: {exc}")
            continue
        rows.extend(r.into_row() for r in found)  # thousands on a long log
    return rows, travel_valid


def _write_travel(writer: NormalizedWriter, travel: TravelDistance, rate_hz: float) -> int:
    """The travel channel from its streamed distance, a span of blocks at a time (the same
    messages as one `add_blocks` call of the whole channel); its valid sample count."""
    writer.add_channel(ChannelLayout("travel", TRAVEL_FIELDS, TRAVEL_UNITS, "derived"))
    step = max(1, round(rate_hz))
    count = 0
    for s0, values, valid in travel_spans(travel.distance, rate_hz, step * RESAMPLE_BLOCKS):
        writer.add_blocks("travel", s0, values, valid.astype(np.uint8), step)
        count += int(valid.sum())
    return count
