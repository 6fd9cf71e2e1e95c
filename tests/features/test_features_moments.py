"""The four moments against scipy.stats, NaN handling and undefined cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from terrainlog.features.moments import MOMENTS, moments


def test_matches_scipy_biased_estimators() -> None:
    x = np.random.default_rng(0).gamma(2.0, size=(5, 3, 200))
    got = moments(x)
    assert got.shape == (5, 3, len(MOMENTS))
    np.testing.assert_allclose(got[..., 0], x.mean(axis=-1))
    np.testing.assert_allclose(got[..., 1], x.var(axis=-1))
    np.testing.assert_allclose(got[..., 2], stats.skew(x, axis=-1, bias=True))
    np.testing.assert_allclose(got[..., 3], stats.kurtosis(x, axis=-1, fisher=False, bias=True))


def test_normal_signal_has_kurtosis_three_not_zero() -> None:
    x = np.random.default_rng(1).standard_normal(200_000)
    assert moments(x)[3] == pytest.approx(3.0, abs=0.05)


def test_nan_samples_are_left_out() -> None:
    x = np.random.default_rng(2).standard_normal(50)
    holed = x.copy()
    holed[[3, 10, 40]] = np.nan
    np.testing.assert_allclose(moments(holed), moments(np.delete(x, [3, 10, 40])))


def test_constant_and_empty_signals() -> None:
    got = moments(np.array([[2.0, 2.0, 2.0], [np.nan, np.nan, np.nan]]))
    assert got[0, 0] == 2.0 and got[0, 1] == 0.0
    assert np.isnan(got[0, 2]) and np.isnan(got[0, 3])
    assert np.isnan(got[1]).all()
