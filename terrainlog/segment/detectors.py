"""The three ways the seeds cut a log: contact (stance) phases, distance patches, time windows.

Every detector works on clock-sample arrays and returns half-open index intervals
[start, end) on the log's common clock.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from terrainlog.errors import TerrainlogError

__all__ = [
    "SegmentationError",
    "accel_sign_contacts",
    "distance_patches",
    "force_threshold_contacts",
    "slip",
    "time_windows",
    "travel_steps_in_place",
    "travelled_distance",
    "travelled_distance_in_place",
]

F64 = npt.NDArray[np.float64]
SPAN = 1 << 16  # clock samples a span-wise pass holds at once
Intervals = npt.NDArray[np.int64]  # shape (n, 2): start, end (exclusive)


class SegmentationError(TerrainlogError, ValueError):
    """Parameters that cannot segment this log (too long a window, a zero patch length…)."""


def _runs(mask: npt.NDArray[np.bool_]) -> Intervals:
    """[start, end) of every run of True in `mask`."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.column_stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)]).astype(
        np.int64
    )


def time_windows(n_samples: int, rate_hz: float, length_s: float, stride_s: float) -> Intervals:
    """Windows of `length_s` every `stride_s`; only whole windows (Puppy II, BorealTC)."""
    length = round(length_s * rate_hz)
    stride = round(stride_s * rate_hz)
    if length < 1 or stride < 1:
        raise SegmentationError(
            f"window length {length_s} s and stride {stride_s} s must each span at least one "
            f"sample at {rate_hz:g} Hz"
        )
    if length > n_samples:
        raise SegmentationError(
            f"window length {length_s} s ({length} samples) is longer than the log "
            f"({n_samples} samples, {n_samples / rate_hz:.2f} s)"
        )
    starts = np.arange(0, n_samples - length + 1, stride, dtype=np.int64)
    return np.column_stack([starts, starts + length])


def travelled_distance(speed: F64, valid: npt.NDArray[np.bool_], rate_hz: float) -> F64:
    """Cumulative travelled distance (m) from a speed (m/s): d = sum |v| dt.

    Stops (v = 0) and invalid samples do not advance the distance; reversing does, since the
    wheels still travel over ground.
    """
    return travelled_distance_in_place(np.array(speed, dtype=np.float64), valid, rate_hz)


def travelled_distance_in_place(
    speed: F64, valid: npt.NDArray[np.bool_], rate_hz: float, out: F64 | None = None
) -> F64:
    """`travelled_distance`, bit for bit, overwriting `speed` (its steps) and writing the
    distance into `out` where given: two floats and a flag per sample at the peak."""
    if len(speed) == 0:
        return speed if out is None else out
    travel_steps_in_place(speed, valid, rate_hz)
    distance = np.empty(len(speed)) if out is None else out
    distance[0] = 0.0
    np.cumsum(speed[:-1], out=distance[1:])
    return distance


def travel_steps_in_place(speed: F64, valid: npt.NDArray[np.bool_], rate_hz: float) -> F64:
    """The distance each sample adds, |v| dt (0 where stopped, invalid or not finite),
    written over `speed`; the distance is their running sum."""
    np.abs(speed, out=speed)
    moving = np.isfinite(speed)
    moving &= valid
    np.logical_not(moving, out=moving)
    speed[moving] = 0.0
    speed /= rate_hz
    return speed


def distance_patches(distance: F64, length_m: float) -> Intervals:
    """A new patch every `length_m` of travelled distance (SherpaTT uses 0.3 m).

    Sample i belongs to patch floor(distance[i] / length_m); the last patch may be shorter.
    """
    if not length_m > 0:
        raise SegmentationError(f"patch length must be positive, got {length_m} m")
    if len(distance) == 0:
        return np.empty((0, 2), np.int64)
    if not np.isfinite(distance[-1]):
        raise SegmentationError(
            "travelled distance is not finite: a speed field holds an impossible value "
            f"(the distance reaches {distance[-1]} m); check the speed fields and their units"
        )
    starts = [np.zeros(1, np.int64)]
    for s0 in range(1, len(distance), SPAN):  # patch indices a span at a time: O(span) memory
        part = distance[s0 - 1 : s0 + SPAN]
        index = np.floor(part / length_m + 1e-12).astype(np.int64)
        starts.append(np.flatnonzero(index[1:] != index[:-1]) + s0)
    first = np.concatenate(starts)
    ends = np.concatenate([first[1:], [len(distance)]])
    return np.column_stack([first, ends]).astype(np.int64)


def slip(wheel_speed: F64, ground_speed: F64) -> F64:
    """Longitudinal slip per sample, SherpaTT's equation 9.

    s = d (1 - (V / wR)^d) with d = +1 when wR - V >= 0 (accelerating) and -1 otherwise
    (braking): s = 1 - V/(wR) when accelerating, wR/V - 1 when braking. `wheel_speed` is
    wR in m/s; `ground_speed` is V (from DGPS). Undefined (0/0) samples are NaN.
    """
    w = np.asarray(wheel_speed, dtype=np.float64)
    v = np.asarray(ground_speed, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        accelerating = 1.0 - v / w
        braking = w / v - 1.0
    out = np.where(w - v >= 0, accelerating, braking)
    out[~np.isfinite(out)] = np.nan
    return np.asarray(out, dtype=np.float64)


def _window_means(x: F64, width: int) -> F64:
    """m[t] = mean of x[t : t + width] for every t where the window fits."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    return np.asarray((c[width:] - c[:-width]) / width, dtype=np.float64)


def _run_centres(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    runs = _runs(mask)
    return np.asarray((runs[:, 0] + runs[:, 1] - 1) // 2, dtype=np.int64)


def accel_sign_contacts(
    accel: F64, window: int, savgol_window: int = 11, savgol_order: int = 3
) -> Intervals:
    """Stance phases from a leg accelerometer axis (the contrastive paper, section II-B).

    The signal is smoothed with a Savitzky-Golay filter; touchdown is where the means of three
    consecutive sliding windows are above zero and the fourth below, lift-off the other way
    round. Each rule fires over a short run of positions; the event is placed at the run's
    centre, at the boundary between the third and fourth window.
    """
    if window < 1:
        raise SegmentationError(f"sliding window must be at least 1 sample, got {window}")
    if savgol_window <= savgol_order or savgol_window % 2 == 0:
        raise SegmentationError(
            f"Savitzky-Golay window must be odd and above the order {savgol_order}, "
            f"got {savgol_window}"
        )
    x = np.nan_to_num(np.asarray(accel, dtype=np.float64))
    if len(x) < max(4 * window, savgol_window):
        raise SegmentationError(
            f"log of {len(x)} samples is shorter than four sliding windows of {window}"
        )
    from scipy.signal import savgol_filter  # scipy.signal takes seconds to import

    smooth = savgol_filter(x, savgol_window, savgol_order)
    m = _window_means(smooth, window)
    a, b, c, d = (m[k * window : len(m) - (3 - k) * window] for k in range(4))
    down = (a > 0) & (b > 0) & (c > 0) & (d < 0)
    up = (a < 0) & (b < 0) & (c < 0) & (d > 0)
    touchdowns = _run_centres(down) + 3 * window
    liftoffs = _run_centres(up) + 3 * window
    return _pair(touchdowns, liftoffs, len(x))


def force_threshold_contacts(force: F64, high: float, low: float) -> Intervals:
    """Stance phases from a normal force with hysteresis: on above `high`, off below `low`.

    The onset is moved back to where the force last rose through `low`, and the end to where it
    fell through `low`, so the threshold's lag does not bias the boundaries.
    """
    if not high > low:
        raise SegmentationError(f"the high threshold ({high}) must exceed the low one ({low})")
    f = np.nan_to_num(np.asarray(force, dtype=np.float64))
    above_low = f > low
    out = []
    for start, end in _runs(above_low):
        if (f[start:end] > high).any():
            out.append((start, end))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def _pair(starts: npt.NDArray[np.int64], ends: npt.NDArray[np.int64], n: int) -> Intervals:
    """Each start with the first end after it; unmatched events at the log's edges drop."""
    out: list[tuple[int, int]] = []
    j = 0
    for s in starts:
        while j < len(ends) and ends[j] <= s:
            j += 1
        if j == len(ends):
            break
        if out and s < out[-1][1]:
            continue
        out.append((int(s), int(ends[j])))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)
