"""SAIL-R's hand-designed per-step features (Table 1 of seed 001), from the channels X has.

Per foot `<f>` with normal taxels (`taxels/<f>.normal_<i>`), over one step (a contact
segment), with the "sum" the sum of the foot's normal taxels and `<j>` = `<f>` +
`drive_joint` the motor that drives the leg:

| Table 1 | feature | name |
|---|---|---|
| 1 | peak amplitude of sum | `<f>.sum.peak` |
| 2 | area under curve of sum (impulse, N s; trapezoids at `rate_hz`) | `<f>.sum.area` |
| 5 | average amplitude of sum | `<f>.sum.mean` |
| 7-11 | peak of each normal taxel | `<f>.normal_<i>.peak` |
| 12-16 | ratio of each taxel's peak to the peak of the sum | `<f>.normal_<i>.peak_ratio` |
| 17-19 | min, max, average shear (`taxels/<f>.shear`) | `<f>.shear.min`, `.max`, `.mean` |
| 24-28 | average normal force of each taxel | `<f>.normal_<i>.mean` |
| 3 | motor RPM (measured: mean abs(`joints/<j>.velocity`) in rev/min) | `<f>.rpm.mean` |
| 20 | motor RPM at the peak of the sum | `<f>.rpm.at_sum_peak` |
| 29-33 | motor RPM at each taxel's peak | `<f>.normal_<i>.rpm_at_peak` |
| 21 | input current at the peak of the sum (`joints/<j>.current`) | `<f>.current.at_sum_peak` |
| 22-23 | input current average and range | `<f>.current.mean`, `.range` |
| - | time from the start to the peak of the sum (s); not in Table 1 | `<f>.sum.time_to_peak` |

Table 1's other gait parameters (the ratio T_s / T_c and omega_slow) are settings of SAIL-R's
gait controller that no log carries, so they are left out. The seed's robot has five normal
taxels per foot; any number works. `rate_hz` is the sampling rate of X as given (after
resampling a step to a fixed length, the rate of the resampled samples).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, TransformerMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import check_is_fitted  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.channels import ChannelSet, MissingChannelsError, check_channel_names
from terrainlog.features.segments import F64, as_segments, check_n_features

__all__ = ["STEP_SOURCES", "StepFeatures", "step_features"]

STEP_SOURCES = ("taxels/{name}.normal_{i}",)
RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)

Named = list[tuple[str, F64]]


def _at(values: F64, index: npt.NDArray[np.intp]) -> F64:
    """values (segments, samples) at one sample index per segment."""
    picked: F64 = np.take_along_axis(values, index[:, None], axis=1)[:, 0]
    return picked


def _sum_features(total: F64, rate_hz: float) -> Named:
    peak = total.max(axis=1)
    dt = 1.0 / rate_hz
    area: F64 = (
        np.asarray(np.trapezoid(total, dx=dt, axis=1), dtype=np.float64)
        if total.shape[1] > 1
        else total[:, 0] * dt
    )
    return [
        ("sum.peak", peak),
        ("sum.area", area),
        ("sum.mean", total.mean(axis=1)),
        ("sum.time_to_peak", np.argmax(total, axis=1) * dt),
    ]


def _taxel_features(segments: F64, rows: list[int], cs: ChannelSet, peak_sum: F64) -> Named:
    out: Named = []
    safe = np.abs(peak_sum) > 1e-12
    for row in rows:
        taxel = cs.names[row].partition("/")[2].partition(".")[2]  # normal_<i>
        peak = segments[:, row].max(axis=1)
        ratio = np.where(safe, peak / np.where(safe, peak_sum, 1.0), np.nan)
        out += [
            (f"{taxel}.peak", peak),
            (f"{taxel}.peak_ratio", ratio),
            (f"{taxel}.mean", segments[:, row].mean(axis=1)),
        ]
    return out


def _motor_features(
    segments: F64, rows: list[int], cs: ChannelSet, joint: str, sum_peak: npt.NDArray[np.intp]
) -> Named:
    out: Named = []
    vel, cur = cs.row(f"joints/{joint}.velocity"), cs.row(f"joints/{joint}.current")
    if vel is not None:
        rpm = np.abs(segments[:, vel]) * RPM_PER_RAD_S
        out += [("rpm.mean", rpm.mean(axis=1)), ("rpm.at_sum_peak", _at(rpm, sum_peak))]
        for row in rows:
            taxel = cs.names[row].partition("/")[2].partition(".")[2]
            at_peak = np.argmax(segments[:, row], axis=1)
            out.append((f"{taxel}.rpm_at_peak", _at(rpm, at_peak)))
    if cur is not None:
        current = segments[:, cur]
        out += [
            ("current.at_sum_peak", _at(current, sum_peak)),
            ("current.mean", current.mean(axis=1)),
            ("current.range", current.max(axis=1) - current.min(axis=1)),
        ]
    return out


def _foot_features(
    segments: F64, foot: str, rows: list[int], cs: ChannelSet, *, rate_hz: float, joint: str
) -> Named:
    total = segments[:, rows].sum(axis=1)
    out = _sum_features(total, rate_hz)
    out += _taxel_features(segments, rows, cs, total.max(axis=1))
    shear = cs.row(f"taxels/{foot}.shear")
    if shear is not None:
        s = segments[:, shear]
        out += [("shear.min", s.min(axis=1)), ("shear.max", s.max(axis=1))]
        out.append(("shear.mean", s.mean(axis=1)))
    out += _motor_features(segments, rows, cs, joint, np.argmax(total, axis=1))
    return [(f"{foot}.{name}", values) for name, values in out]


def step_features(
    segments: F64, cs: ChannelSet, rate_hz: float, drive_joint: str = ""
) -> tuple[list[str], F64]:
    """Feature names and values (segments, features) for every foot with normal taxels."""
    if not cs.feet:
        raise MissingChannelsError("sailr step features", STEP_SOURCES, cs.names)
    named: Named = []
    for foot, rows in cs.feet.items():
        named += _foot_features(segments, foot, rows, cs, rate_hz=rate_hz, joint=foot + drive_joint)
    values: F64 = np.stack([v for _n, v in named], axis=1)
    return [n for n, _v in named], values


class StepFeatures(TransformerMixin, BaseEstimator):  # type: ignore[misc]
    """X (steps, channels, samples) -> SAIL-R's per-step features of every foot."""

    def __init__(
        self, channel_names: tuple[str, ...] = (), rate_hz: float = 100.0, drive_joint: str = ""
    ) -> None:
        self.channel_names = channel_names
        self.rate_hz = rate_hz
        self.drive_joint = drive_joint

    def _channels(self) -> ChannelSet:
        cs = ChannelSet(check_channel_names(self.channel_names))
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if not cs.feet:
            raise MissingChannelsError("sailr step features", STEP_SOURCES, cs.names)
        return cs

    def fit(self, X: object, y: object = None) -> StepFeatures:
        cs = self._channels()
        segments = as_segments(X, len(cs.names), type(self).__name__)
        self.n_features_in_ = segments.shape[1] * segments.shape[2]
        names, _values = step_features(segments[:1], cs, float(self.rate_hz), self.drive_joint)
        self.feature_names_ = names
        return self

    def transform(self, X: object) -> F64:
        check_is_fitted(self)
        cs = self._channels()
        segments = as_segments(X, len(cs.names), type(self).__name__)
        check_n_features(segments, self.n_features_in_, type(self).__name__)
        return step_features(segments, cs, float(self.rate_hz), self.drive_joint)[1]

    def get_feature_names_out(self, input_features: object = None) -> npt.NDArray[np.str_]:
        check_is_fitted(self)
        return np.asarray(self.feature_names_, dtype=str)

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags
