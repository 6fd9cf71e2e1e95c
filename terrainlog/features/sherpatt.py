"""SherpaTT's proprioceptive features (Table 3 of seed 002), from whatever channels X has.

Per instance (a wheel, a leg, a joint) the signals its fields allow, then the four moments
of each over the segment (`moments`). With `<w>` an instance and `<j>` = `<w>` +
`drive_joint`:

| signal | equation | from |
|---|---|---|
| fx, fz | F_X, F_Z | `wrench/<w>.force.x`, `.force.z` |
| torque | T_D | `wrench/<w>.torque.y`, else `joints/<j>.effort` |
| current | C_D | `wheels/<w>.current`, else `joints/<j>.current` |
| p_mech | (2) P_M = T_D * omega, or v * F_X | see omega and v below |
| p_elec | (3) P_E = V * I * d_PWM | `joints/<j>.voltage`, `.current`, `.pwm` (d = 1 without it) |
| mu1, mu2, mu3 | (4)-(6) F_X / F_Z, T_D / (R F_Z), C_D / (R F_Z) | |
| accel_x, _y, _z | a_X, a_Y, a_Z | `leg_accel/<w>.x` ..., body: `imu/linear_acceleration.*` |
| speed_dev | (7) abs(omega - mean omega of the instances) | needs two instances |
| ls1, ls2, ls3 | (8) mu_i / s | s: `travel/<w>.slip` (equation 9, written at ingest) |
| sinkage | (10) R (1 - cos(2 (T_D / R - F_X) / F_Z)) | only with `wheel_radius_m` |

omega is `wheels/<w>.angular_speed`, else `joints/<j>.velocity`; v is
`wheels/<w>.linear_speed`.

Ratios are NaN where the load |F_Z| is under `min_load_n` or the slip |s| under `min_slip`
(a leg in swing, a wheel rolling freely), and their moments are taken over the other
samples. Without `wheel_radius_m`, mu2 and mu3 use R = 1: a constant factor, which
standardisation removes. F_Z is kept as a signal too (the seed's table does not list it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, TransformerMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import check_is_fitted  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.channels import ChannelSet, MissingChannelsError, check_channel_names
from terrainlog.features.moments import MOMENTS, moments
from terrainlog.features.segments import F64, as_segments, check_n_features

__all__ = ["SHERPATT_SOURCES", "SherpaTTFeatures", "sherpatt_signals"]

# The fields SherpaTT's features are made of; any one of them gives some features.
SHERPATT_SOURCES = (
    "wrench/{name}.force.x",
    "wrench/{name}.force.z",
    "wrench/{name}.torque.y",
    "wheels/{name}.current",
    "wheels/{name}.angular_speed",
    "wheels/{name}.linear_speed",
    "joints/{name}.effort",
    "joints/{name}.current",
    "joints/{name}.velocity",
    "leg_accel/{name}.x",
    "imu/linear_acceleration.x",
    "imu/linear_acceleration.z",
)

Compute = Callable[[F64], F64]  # X (segments, channels, samples) -> (segments, samples)


@dataclass(frozen=True)
class _Params:
    radius: float | None
    drive_joint: str
    min_load: float
    min_slip: float


@dataclass(frozen=True)
class _Rows:
    """Rows of one instance's primary quantities (None where X lacks them)."""

    fx: int | None
    fz: int | None
    torque: int | None
    current: int | None
    omega: int | None
    speed: int | None
    voltage: int | None
    pwm: int | None
    slip: int | None
    accel: tuple[int | None, int | None, int | None]


def _rows_of(cs: ChannelSet, w: str, j: str) -> _Rows:
    return _Rows(
        fx=cs.row(f"wrench/{w}.force.x"),
        fz=cs.row(f"wrench/{w}.force.z"),
        torque=cs.first(f"wrench/{w}.torque.y", f"joints/{j}.effort"),
        current=cs.first(f"wheels/{w}.current", f"joints/{j}.current"),
        omega=cs.first(f"wheels/{w}.angular_speed", f"joints/{j}.velocity"),
        speed=cs.row(f"wheels/{w}.linear_speed"),
        voltage=cs.row(f"joints/{j}.voltage"),
        pwm=cs.row(f"joints/{j}.pwm"),
        slip=cs.row(f"travel/{w}.slip"),
        accel=(
            cs.row(f"leg_accel/{w}.x"),
            cs.row(f"leg_accel/{w}.y"),
            cs.row(f"leg_accel/{w}.z"),
        ),
    )


def _instances(cs: ChannelSet, drive_joint: str) -> list[str]:
    names = cs.instances("wrench", [".force.x", ".force.z", ".torque.y"])
    for channel, ends in (
        ("wheels", [".current", ".angular_speed", ".linear_speed"]),
        ("leg_accel", [".x", ".y", ".z"]),
        ("joints", [f"{drive_joint}.{f}" for f in ("effort", "current", "velocity", "voltage")]),
    ):
        names += [n for n in cs.instances(channel, ends) if n not in names]
    return names


def _raw(row: int) -> Compute:
    return lambda x: x[:, row]


def _product(*rows: int) -> Compute:
    return lambda x: np.prod(x[:, list(rows)], axis=1)


def _ratio(num: Compute, den: Compute, floor: float, scale: float = 1.0) -> Compute:
    def compute(x: F64) -> F64:
        d = den(x)
        ok = np.abs(d) >= floor
        out: F64 = np.where(ok, num(x) / np.where(ok, d * scale, 1.0), np.nan)
        return out

    return compute


def _sinkage(rows: _Rows, p: _Params) -> Compute | None:
    if p.radius is None or rows.torque is None or rows.fx is None or rows.fz is None:
        return None
    radius, torque, fx = p.radius, rows.torque, rows.fx
    pull = _ratio(lambda x: x[:, torque] / radius - x[:, fx], _raw(rows.fz), p.min_load)
    return lambda x: radius * (1.0 - np.cos(2.0 * pull(x)))


def _frictions(rows: _Rows, p: _Params) -> list[tuple[str, Compute]]:
    if rows.fz is None:
        return []
    fz, radius = _raw(rows.fz), p.radius or 1.0
    out = []
    for name, num, scale in (
        ("mu1", rows.fx, 1.0),
        ("mu2", rows.torque, radius),
        ("mu3", rows.current, radius),
    ):
        if num is not None:
            out.append((name, _ratio(_raw(num), fz, p.min_load, scale)))
    return out


def _stiffnesses(
    mus: list[tuple[str, Compute]], rows: _Rows, p: _Params
) -> list[tuple[str, Compute]]:
    if rows.slip is None:
        return []
    slip = _raw(rows.slip)
    return [(f"ls{name[-1]}", _ratio(mu, slip, p.min_slip)) for name, mu in mus]


def _powers(rows: _Rows) -> list[tuple[str, Compute]]:
    out: list[tuple[str, Compute]] = []
    if rows.torque is not None and rows.omega is not None:
        out.append(("p_mech", _product(rows.torque, rows.omega)))
    elif rows.speed is not None and rows.fx is not None:
        out.append(("p_mech", _product(rows.speed, rows.fx)))
    if rows.voltage is not None and rows.current is not None:
        parts = [rows.voltage, rows.current] + ([rows.pwm] if rows.pwm is not None else [])
        out.append(("p_elec", _product(*parts)))
    return out


def _instance_signals(rows: _Rows, p: _Params) -> list[tuple[str, Compute]]:
    out = [
        (name, _raw(row))
        for name, row in (
            ("fx", rows.fx),
            ("fz", rows.fz),
            ("torque", rows.torque),
            ("current", rows.current),
        )
        if row is not None
    ]
    out += _powers(rows)
    mus = _frictions(rows, p)
    out += mus
    out += [
        (f"accel_{a}", _raw(r)) for a, r in zip("xyz", rows.accel, strict=True) if r is not None
    ]
    out += _stiffnesses(mus, rows, p)
    sink = _sinkage(rows, p)
    return out + ([("sinkage", sink)] if sink is not None else [])


def _speed_deviations(cs: ChannelSet, rows: dict[str, _Rows]) -> dict[str, Compute]:
    """Equation 7 per instance, against the instances whose omega comes from one channel."""
    groups: dict[str, list[int]] = {}
    for r in rows.values():
        if r.omega is not None:
            groups.setdefault(cs.names[r.omega].partition("/")[0], []).append(r.omega)
    out: dict[str, Compute] = {}
    for w, r in rows.items():
        if r.omega is None:
            continue
        group = groups[cs.names[r.omega].partition("/")[0]]
        if len(group) > 1:
            out[w] = _deviation(r.omega, group)
    return out


def _deviation(row: int, group: list[int]) -> Compute:
    return lambda x: np.abs(x[:, row] - x[:, group].mean(axis=1))


def sherpatt_signals(cs: ChannelSet, params: _Params) -> list[tuple[str, Compute]]:
    """("<instance>.<signal>", compute) for every signal the channels allow, in order."""
    found = {w: _rows_of(cs, w, w + params.drive_joint) for w in _instances(cs, params.drive_joint)}
    deviations = _speed_deviations(cs, found)
    out: list[tuple[str, Compute]] = []
    for w, rows in found.items():
        signals = _instance_signals(rows, params)
        if w in deviations:
            signals.append(("speed_dev", deviations[w]))
        out += [(f"{w}.{name}", compute) for name, compute in signals]
    for axis in "xyz":
        row = cs.row(f"imu/linear_acceleration.{axis}")
        if row is not None:
            out.append((f"imu.accel_{axis}", _raw(row)))
    return out


class SherpaTTFeatures(TransformerMixin, BaseEstimator):  # type: ignore[misc]
    """X (segments, channels, samples) -> the four moments of every SherpaTT signal.

    Output columns are named "<instance>.<signal>.<moment>" (`get_feature_names_out`);
    undefined values (a ratio with no loaded sample, the skewness of a constant) are NaN.
    """

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        wheel_radius_m: float | None = None,
        drive_joint: str = "",
        min_load_n: float = 1.0,
        min_slip: float = 0.01,
    ) -> None:
        self.channel_names = channel_names
        self.wheel_radius_m = wheel_radius_m
        self.drive_joint = drive_joint
        self.min_load_n = min_load_n
        self.min_slip = min_slip

    def _plan(self) -> list[tuple[str, Compute]]:
        cs = ChannelSet(check_channel_names(self.channel_names))
        if self.wheel_radius_m is not None and not self.wheel_radius_m > 0:
            raise ValueError(f"wheel_radius_m must be positive, got {self.wheel_radius_m}")
        params = _Params(self.wheel_radius_m, self.drive_joint, self.min_load_n, self.min_slip)
        plan = sherpatt_signals(cs, params)
        if not plan:
            raise MissingChannelsError("sherpatt features", SHERPATT_SOURCES, cs.names)
        return plan

    def fit(self, X: object, y: object = None) -> SherpaTTFeatures:
        plan = self._plan()
        segments = as_segments(X, len(self.channel_names), type(self).__name__)
        self.n_features_in_ = segments.shape[1] * segments.shape[2]
        self.signal_names_ = [name for name, _c in plan]
        return self

    def transform(self, X: object) -> F64:
        check_is_fitted(self)
        segments = as_segments(X, len(self.channel_names), type(self).__name__)
        check_n_features(segments, self.n_features_in_, type(self).__name__)
        signals = np.stack([compute(segments) for _n, compute in self._plan()], axis=1)
        out: F64 = moments(signals).reshape(len(segments), -1)
        return out

    def get_feature_names_out(self, input_features: object = None) -> npt.NDArray[np.str_]:
        check_is_fitted(self)
        return np.asarray([f"{s}.{m}" for s in self.signal_names_ for m in MOMENTS], dtype=str)

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags
