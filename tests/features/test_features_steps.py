"""SAIL-R's per-step features on a step whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from terrainlog.features import MissingChannelsError, StepFeatures
from terrainlog.features.steps import RPM_PER_RAD_S

NAMES = (
    "taxels/f.normal_0",
    "taxels/f.normal_1",
    "taxels/f.shear",
    "joints/f_hip.velocity",
    "joints/f_hip.current",
)


def _step() -> np.ndarray:
    t = np.arange(11, dtype=float)
    n0 = np.minimum(t, 10 - t)  # peak 5 at sample 5
    n1 = np.where(t == 8, 4.0, 1.0)  # peak 4 at sample 8
    shear = t - 3
    velocity = -0.1 * t
    current = 2 + 0.5 * t
    return np.stack([n0, n1, shear, velocity, current])[None]


def test_table_one_features() -> None:
    x = _step()
    tr = StepFeatures(NAMES, rate_hz=10.0, drive_joint="_hip").fit(x)
    got = dict(zip(tr.get_feature_names_out().tolist(), tr.transform(x)[0], strict=True))
    total = x[0, 0] + x[0, 1]
    assert got["f.sum.peak"] == total.max() == 6.0
    assert got["f.sum.area"] == pytest.approx(np.trapezoid(total, dx=0.1))
    assert got["f.sum.mean"] == pytest.approx(total.mean())
    assert got["f.sum.time_to_peak"] == pytest.approx(0.5)
    assert got["f.normal_1.peak"] == 4.0
    assert got["f.normal_1.peak_ratio"] == pytest.approx(4.0 / 6.0)
    assert got["f.normal_0.mean"] == pytest.approx(x[0, 0].mean())
    assert (got["f.shear.min"], got["f.shear.max"]) == (-3.0, 7.0)
    assert got["f.rpm.mean"] == pytest.approx(0.5 * RPM_PER_RAD_S)
    assert got["f.rpm.at_sum_peak"] == pytest.approx(0.5 * RPM_PER_RAD_S)
    assert got["f.normal_1.rpm_at_peak"] == pytest.approx(0.8 * RPM_PER_RAD_S)
    assert got["f.current.at_sum_peak"] == pytest.approx(4.5)
    assert got["f.current.range"] == pytest.approx(5.0)


def test_without_motor_fields_only_taxel_features() -> None:
    tr = StepFeatures(NAMES[:2]).fit(_step()[:, :2])
    assert not [n for n in tr.get_feature_names_out() if "rpm" in n or "current" in n]
    assert len(tr.get_feature_names_out()) == 4 + 2 * 3


def test_needs_normal_taxels() -> None:
    with pytest.raises(MissingChannelsError, match="normal_"):
        StepFeatures(("wrench/f.force.z",)).fit(np.zeros((1, 1, 5)))
