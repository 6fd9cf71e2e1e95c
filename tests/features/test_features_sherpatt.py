"""SherpaTT's signals from named channels: which exist, and that each is its equation."""

from __future__ import annotations

import numpy as np
import pytest

from terrainlog.features import MissingChannelsError, SherpaTTFeatures
from terrainlog.features.moments import MOMENTS

WHEELS = (
    "wrench/fl.force.x",
    "wrench/fl.force.z",
    "wrench/fl.torque.y",
    "wheels/fl.current",
    "wheels/fl.angular_speed",
    "wheels/fr.angular_speed",
    "joints/fl.voltage",
    "joints/fl.pwm",
    "travel/fl.slip",
    "imu/linear_acceleration.x",
)
R = 0.3


def _data(n: int = 4, t: int = 30) -> np.ndarray:
    rng = np.random.default_rng(0)
    x = rng.uniform(0.5, 2.0, size=(n, len(WHEELS), t))
    x[:, 1] *= 100.0  # a load well above min_load_n
    return x


def _means(tr: SherpaTTFeatures, x: np.ndarray) -> dict[str, np.ndarray]:
    out = tr.transform(x)
    names = tr.get_feature_names_out().tolist()
    return {n[: -len(".mean")]: out[:, i] for i, n in enumerate(names) if n.endswith(".mean")}


def test_signals_the_channels_allow() -> None:
    tr = SherpaTTFeatures(WHEELS, wheel_radius_m=R).fit(_data())
    assert tr.signal_names_ == [
        "fl.fx",
        "fl.fz",
        "fl.torque",
        "fl.current",
        "fl.p_mech",
        "fl.p_elec",
        "fl.mu1",
        "fl.mu2",
        "fl.mu3",
        "fl.ls1",
        "fl.ls2",
        "fl.ls3",
        "fl.sinkage",
        "fl.speed_dev",
        "fr.speed_dev",
        "imu.accel_x",
    ]
    assert len(tr.get_feature_names_out()) == 4 * len(tr.signal_names_)
    assert tr.get_feature_names_out()[:4].tolist() == [f"fl.fx.{m}" for m in MOMENTS]


def test_each_signal_is_its_equation() -> None:
    x = _data()
    fx, fz, td, cd, w, w2, v, pwm, s = (x[:, i] for i in range(9))
    got = _means(SherpaTTFeatures(WHEELS, wheel_radius_m=R).fit(x), x)
    expected = {
        "fl.p_mech": td * w,
        "fl.p_elec": v * cd * pwm,
        "fl.mu1": fx / fz,
        "fl.mu2": td / (R * fz),
        "fl.mu3": cd / (R * fz),
        "fl.ls1": fx / fz / s,
        "fl.sinkage": R * (1 - np.cos(2 * (td / R - fx) / fz)),
        "fl.speed_dev": np.abs(w - (w + w2) / 2),
    }
    for name, signal in expected.items():
        np.testing.assert_allclose(got[name], signal.mean(axis=1), err_msg=name)


def test_ratios_skip_unloaded_samples() -> None:
    x = _data(n=1)
    x[0, 1, :10] = 0.2  # F_Z under min_load_n = 1 N for the first 10 samples
    got = _means(SherpaTTFeatures(WHEELS).fit(x), x)
    np.testing.assert_allclose(got["fl.mu1"], (x[0, 0, 10:] / x[0, 1, 10:]).mean())


def test_without_a_radius_no_sinkage_and_unit_radius() -> None:
    x = _data()
    tr = SherpaTTFeatures(WHEELS).fit(x)
    assert "fl.sinkage" not in tr.signal_names_
    np.testing.assert_allclose(_means(tr, x)["fl.mu2"], (x[:, 2] / x[:, 1]).mean(axis=1))


def test_mechanical_power_from_speed_and_force_without_torque() -> None:
    names = ("wrench/w.force.x", "wheels/w.linear_speed")
    x = _data(t=10)[:, :2]
    got = _means(SherpaTTFeatures(names).fit(x), x)
    np.testing.assert_allclose(got["w.p_mech"], (x[:, 0] * x[:, 1]).mean(axis=1))


def test_legs_find_their_drive_joint() -> None:
    names = ("wrench/lf.force.z", "joints/lf_femur.effort", "joints/lf_femur.velocity")
    tr = SherpaTTFeatures(names, drive_joint="_femur").fit(np.ones((2, 3, 5)))
    assert tr.signal_names_ == ["lf.fz", "lf.torque", "lf.p_mech", "lf.mu2"]


def test_no_usable_channel_names_what_is_needed() -> None:
    with pytest.raises(MissingChannelsError, match=r"wrench/\{name\}\.force\.x"):
        SherpaTTFeatures(("gnss/east", "gnss/north")).fit(np.zeros((2, 2, 5)))


def test_rejects_nan_and_checks_width_at_transform() -> None:
    x = _data()
    tr = SherpaTTFeatures(WHEELS).fit(x)
    with pytest.raises(ValueError, match="NaN"):
        tr.transform(np.where(x > 1.9, np.nan, x))
    with pytest.raises(ValueError, match="expecting"):
        tr.transform(x[:, :, :20])
