"""The derived `travel` channel: distance, speed and, where DGPS gives the ground speed, slip."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from terrainlog.segment.detectors import slip
from terrainlog.segment.run import Signals, distance_of
from terrainlog.segment.spec import PatchSpec

__all__ = ["HIGH_SLIP", "derive_travel"]

F64 = npt.NDArray[np.float64]
HIGH_SLIP = 0.5  # SherpaTT labels |s| > 0.5 as high slip


def _rate_of(distance: F64, rate_hz: float, span_s: float = 1.0) -> F64:
    """Speed (m/s) from a cumulative distance, smoothed with a `span_s` moving average."""
    if len(distance) < 2:
        return np.zeros(len(distance))
    width = max(1, round(span_s * rate_hz)) | 1
    raw = np.gradient(distance) * rate_hz
    kernel = np.ones(min(width, len(raw))) / min(width, len(raw))
    return np.asarray(np.convolve(raw, kernel, mode="same"), dtype=np.float64)


def derive_travel(
    signals: Signals, spec: PatchSpec
) -> tuple[list[str], list[str], F64, npt.NDArray[np.bool_]]:
    """Fields, units, (fields, samples) values and validity of the travel channel."""
    distance = distance_of(signals, spec)
    fields, units, rows = ["distance", "speed"], ["m", "m/s"], [distance]
    rows.append(_rate_of(distance, signals.rate_hz))
    gnss_fields = signals.fields("gnss")
    if spec.source == "wheels" and {"east", "north"} <= set(gnss_fields):
        ground = _rate_of(distance_of(signals, PatchSpec(source="gnss")), signals.rate_hz)
        wheels = [(f.rsplit(".", 1)[0], f, 1.0) for f in spec.speed_fields]
        wheels += [(f.rsplit(".", 1)[0], f, spec.wheel_radius_m) for f in spec.angular_fields]
        for member, name, radius in wheels:
            wheel, ok = signals.get("wheels", name)
            s = slip(np.where(ok, np.abs(wheel) * radius, np.nan), ground)
            fields += [f"{member}.slip", f"{member}.high_slip"]
            units += ["1", "1"]
            rows += [s, np.where(np.isfinite(s), (np.abs(s) > HIGH_SLIP).astype(float), np.nan)]
    values = np.vstack(rows)
    valid = np.asarray(np.isfinite(values[:2]).all(axis=0), dtype=bool)
    return fields, units, values, valid
