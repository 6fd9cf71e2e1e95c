"""WB and PC validity indices (SherpaTT equations 15 to 17) against direct computations."""

from __future__ import annotations

import numpy as np
from scipy import stats

from terrainlog.features.validity import pc_index, wb_index


def test_wb_by_hand() -> None:
    # class a: 1, 3 (centroid 2); class b: 6, 8 (centroid 7); overall 4.5
    f = np.array([[1.0], [3.0], [6.0], [8.0]])
    y = ["a", "a", "b", "b"]
    ssw = 1 + 1 + 1 + 1
    ssb = 2 * (2 - 4.5) ** 2 + 2 * (7 - 4.5) ** 2
    np.testing.assert_allclose(wb_index(f, y), [2 * ssw / ssb])


def test_wb_lower_for_the_separating_feature() -> None:
    rng = np.random.default_rng(0)
    y = np.repeat([0, 1, 2], 50)
    f = np.column_stack([y + 0.1 * rng.standard_normal(150), rng.standard_normal(150)])
    wb = wb_index(f, y)
    assert wb[0] < 0.1
    assert wb[1] > 1


def test_wb_is_inf_when_the_class_means_agree() -> None:
    f = np.array([[1.0], [3.0], [3.0], [1.0]])
    assert np.isinf(wb_index(f, [0, 0, 1, 1])[0])


def test_pc_is_abs_pearson_against_the_class_index() -> None:
    rng = np.random.default_rng(1)
    labels = np.array(["mud", "ice", "sand"])[rng.integers(0, 3, 90)]
    codes = np.unique(labels, return_inverse=True)[1]
    f = np.column_stack([-codes + rng.standard_normal(90), rng.standard_normal(90)])
    expected = [abs(stats.pearsonr(f[:, j], codes)[0]) for j in range(2)]
    np.testing.assert_allclose(pc_index(f, labels), expected)


def test_pc_of_a_constant_feature_is_zero() -> None:
    assert pc_index(np.ones((6, 1)), [0, 1, 0, 1, 0, 1])[0] == 0.0
