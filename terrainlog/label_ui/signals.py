"""Which signals a segment's plots show: one plot per channel and unit, the contact's
defining signal first.

- A plot never mixes units: a channel whose fields carry several units (an IMU: m/s^2,
  rad/s and a unit quaternion) becomes one plot per unit, the unit on its axis.
- For a contact of one leg (`member`), a channel with per-leg fields (`lf.force.z`,
  `lf_coxa.current`) shows that leg's fields only, labelled without the leg (`force.z`),
  so the plot of the next leg's contact is the same plot with new data.
- The contact's defining signal (the detector's `channel/field`, e.g. `wrench/force.z` or
  `leg_accel/x`, for that leg) comes first, in a plot of its own.
- Signal colours come from `SIGNAL_PALETTE`, which shares no colour with the terrain
  palette (the path and the label buttons use that one).
- A plot's y range (`y_range`): its data's own (uPlot's automatic range), except for a flat
  signal (constant, or all zero: uPlot would draw 0 on a 0 to 100 axis), which gets a small
  range around its value, and a signal with no finite sample (missing, NaN, infinite),
  which is drawn as "no data" on an axis without values.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "AUTO",
    "FLAT_PAD",
    "SIGNAL_PALETTE",
    "PlotGroup",
    "YRange",
    "defining_field",
    "plot_groups",
    "y_range",
]

FLAT_PAD = 0.1  # a flat signal's axis: its value +- this share of it (+-1 around zero)
FLAT_TOLERANCE = 1e-9  # flat: max - min within this share of the largest magnitude

SIGNAL_PALETTE = (
    "#1b3a5c",  # ink blue
    "#c2185b",  # raspberry
    "#00897b",  # teal
    "#8d6e00",  # ochre
    "#5e35b1",  # violet
    "#37474f",  # slate
    "#ad1457",
    "#00695c",
    "#6d4c41",
    "#283593",
    "#9e9d24",
    "#4e342e",
)


@dataclass(frozen=True)
class PlotGroup:
    """One plot: fields of one channel in one unit."""

    key: str  # the plot's title, constant across segments: "wrench · N"
    channel: str
    unit: str
    fields: tuple[str, ...]  # the log's field names
    labels: tuple[str, ...]  # what the legend says (the leg left out)
    defining: bool = False


def _of_member(fields: Sequence[str], member: str) -> list[str]:
    """The fields of leg `member` (`lf.x`, `lf_coxa.current`), or all when none is."""
    if not member:
        return list(fields)
    mine = [f for f in fields if f.startswith((f"{member}.", f"{member}_"))]
    return mine or list(fields)


def _label(field: str, member: str) -> str:
    for prefix in (f"{member}.", f"{member}_"):
        if member and field.startswith(prefix):
            return field[len(prefix) :]
    return field


def defining_field(
    detector: str, member: str, channels: Mapping[str, tuple[Sequence[str], Sequence[str]]]
) -> tuple[str, str, str] | None:
    """(channel, field, unit) of the signal that defined a contact, from its detector's
    `channel/field` and its leg; None when the log lacks it."""
    if "/" not in detector:
        return None
    channel, field = detector.split("/", 1)
    if channel not in channels:
        return None
    fields, units = channels[channel]
    for name in (f"{member}.{field}", f"{member}_{field}", field):
        if name in fields:
            return channel, name, units[list(fields).index(name)]
    return None


def plot_groups(
    channels: Mapping[str, tuple[Sequence[str], Sequence[str]]],
    shown: Sequence[str],
    member: str = "",
    detector: str = "",
) -> list[PlotGroup]:
    """The plots of a segment: `channels` maps each channel of the log to (fields, units);
    `shown` names the channels to plot, in order; `member` and `detector` describe a
    contact (empty otherwise)."""
    groups: list[PlotGroup] = []
    defining = defining_field(detector, member, channels) if member else None
    if defining is not None:
        channel, field, unit = defining
        groups.append(
            PlotGroup(
                f"defining: {channel}/{_label(field, member)} · {unit}",
                channel,
                unit,
                (field,),
                (_label(field, member),),
                defining=True,
            )
        )
    for channel in shown:
        if channel not in channels:
            continue
        fields, units = channels[channel]
        unit_of = dict(zip(fields, units, strict=True))
        chosen = _of_member(fields, member)
        for unit in dict.fromkeys(unit_of[f] for f in chosen):
            same = tuple(f for f in chosen if unit_of[f] == unit)
            groups.append(
                PlotGroup(
                    f"{channel} · {unit}",
                    channel,
                    unit,
                    same,
                    tuple(_label(f, member) for f in same),
                )
            )
    return groups


@dataclass(frozen=True)
class YRange:
    """How a plot's y axis is drawn: `auto` (from the data), `flat` (the fixed range
    `low`..`high` around a constant value) or `empty` (no finite sample: "no data")."""

    look: str
    low: float = 0.0
    high: float = 0.0


AUTO = YRange("auto")


def y_range(values: npt.ArrayLike) -> YRange:
    """The y axis of a plot of `values` (every series of one plot): automatic, unless the
    finite ones are all one value (a range of `FLAT_PAD` of it either side, +-1 around 0)
    or there is none (`empty`, drawn as "no data" over -1..1 without axis values)."""
    data = np.asarray(values, dtype=np.float64)
    finite = data[np.isfinite(data)]
    if finite.size == 0:
        return YRange("empty", -1.0, 1.0)
    low, high = float(finite.min()), float(finite.max())
    scale = max(abs(low), abs(high))
    if high - low > FLAT_TOLERANCE * scale:
        return AUTO
    middle = (low + high) / 2
    pad = FLAT_PAD * abs(middle) if middle != 0 else 1.0
    return YRange("flat", middle - pad, middle + pad)
