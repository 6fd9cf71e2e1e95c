"""The PUK kernel against its formula, its omega = 1 (Cauchy) case, and PUKSVC."""

from __future__ import annotations

import math

import numpy as np
import pytest

from terrainlog.models.sailr import PUKSVC, puk_kernel


def _direct(x: np.ndarray, y: np.ndarray, omega: float, sigma: float) -> float:
    distance = math.sqrt(sum((a - b) ** 2 for a, b in zip(x, y, strict=True)))
    inner = 2.0 * distance * math.sqrt(2.0 ** (1.0 / omega) - 1.0) / sigma
    return 1.0 / (1.0 + inner**2) ** omega


@pytest.mark.parametrize(("omega", "sigma"), [(0.5, 1.0), (1.0, 2.0), (2.0, 0.7), (7.0, 3.0)])
def test_matches_the_formula(omega: float, sigma: float) -> None:
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((5, 3)), rng.standard_normal((4, 3))
    got = puk_kernel(a, b, omega, sigma)
    expected = [[_direct(x, y, omega, sigma) for y in b] for x in a]
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_the_root_covers_only_the_power_term() -> None:
    # omega = 2, sigma = 1, distance 1: 2 * sqrt(2^0.5 - 1) squared is 4 (sqrt(2) - 1)
    got = puk_kernel([[0.0]], [[1.0]], omega=2.0, sigma=1.0)[0, 0]
    assert got == pytest.approx(1.0 / (1.0 + 4.0 * (math.sqrt(2.0) - 1.0)) ** 2)
    wrong = 1.0 / (1.0 + (2.0 * math.sqrt(2.0**0.5) - 1.0) ** 2) ** 2  # the root misplaced
    assert got != pytest.approx(wrong)


def test_omega_one_is_a_cauchy_kernel() -> None:
    rng = np.random.default_rng(1)
    a, b, sigma = rng.standard_normal((6, 2)), rng.standard_normal((3, 2)), 1.7
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    np.testing.assert_allclose(puk_kernel(a, b, 1.0, sigma), 1.0 / (1.0 + 4.0 * d2 / sigma**2))


def test_gram_is_symmetric_unit_diagonal_and_psd() -> None:
    a = np.random.default_rng(2).standard_normal((20, 4))
    k = puk_kernel(a, a, omega=1.5, sigma=1.2)
    np.testing.assert_allclose(k, k.T)
    np.testing.assert_allclose(np.diag(k), 1.0)
    assert np.linalg.eigvalsh(k).min() > -1e-10


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="omega > 0 and sigma > 0"):
        puk_kernel([[0.0]], [[0.0]], omega=0.0)


def test_svc_separates_rings() -> None:
    rng = np.random.default_rng(3)
    angle = rng.uniform(0, 2 * np.pi, 200)
    radius = np.repeat([0.3, 1.0], 100) + 0.05 * rng.standard_normal(200)
    x = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    y = np.repeat(["inner", "outer"], 100)
    model = PUKSVC(sigma=0.5, C=10.0).fit(x[::2], y[::2])
    assert model.score(x[1::2], y[1::2]) > 0.95
    assert model.decision_function(x[:3]).shape == (3,)
