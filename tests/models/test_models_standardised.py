"""Inputs standardised per row: every registered pipeline keeps its accuracy when one row of X
is rescaled affinely (x 1000 + 5), as when positions in metres sit beside forces in newtons.

The data are `segment_data`'s SYNTHETIC stances with Gaussian noise of 1.5 times each row's
spread added (so that no pipeline is at 1.000 by a wide margin) and one row that carries no
terrain: a random walk with an offset per segment (`odometry/position.x`, a position). That
row is the one rescaled. The pipelines whose features are not scale-invariant (the rockets,
rocket-fusion, rocket-spectral) standardise every row with the training segments' mean and
spread (`row_mean_`, `row_scale_`, saved with the model); the networks and the Puppy II
readouts standardise their own inputs; the feature pipelines' features are affine-invariant
or scaled. Without the standardisation, minirocket on these data moves by 2.5 points (0.892
to 0.917, measured 2026-12-24).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from segment_data import CHANNELS, build, make_segments

from terrainlog.models.persist import load_model, save_model
from terrainlog.models.registry import pipeline_names

ROWS = (*CHANNELS, "odometry/position.x")
SCALED = ROWS.index("odometry/position.x")
# A fast representative subset runs by default: a rocket (standardised here), the network of
# the motivating failure (sailr-cnn), a feature pipeline and a per-step readout.
DEFAULT = {"minirocket", "sailr-cnn", "alof-adaboost", "puppy-lr"}
# FastICA that stops before it converges (tol 1e-4, 400 iterations) makes puppy-rc-sfa's
# accuracy move by several points under a 1e-12 relative perturbation of X: not a scale effect.
UNSTABLE = {"puppy-rc-sfa": "its FastICA cells vary with 1e-12 relative changes of X"}


def _data(per_class: int, seed: int) -> tuple[npt.NDArray[np.float64], Any, Any]:
    x, y, groups = make_segments(per_class=per_class, seed=seed)
    rng = np.random.default_rng(seed + 100)
    x = x + rng.normal(size=x.shape) * x.std(axis=(0, 2), keepdims=True) * 1.5
    steps = rng.normal(size=(len(x), 1, x.shape[2]))
    walk = np.cumsum(steps, axis=2) * 3 + rng.normal(size=(len(x), 1, 1)) * 20
    return np.concatenate([x, walk], axis=1), y, groups


@pytest.fixture(scope="module")
def data() -> tuple[Any, ...]:
    x, y, groups = _data(40, 0)
    x_test, y_test, _ = _data(40, 7)
    return x, y, groups, x_test, y_test


def _rescaled(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    out = x.copy()
    out[:, SCALED] = out[:, SCALED] * 1000.0 + 5.0
    return out


def _accuracy(name: str, data: tuple[Any, ...], transform: Any, **params: Any) -> float:
    x, y, groups, x_test, y_test = data
    model = build(name, ROWS, **params).fit(transform(x), y, groups=groups)
    return float(np.mean(model.predict(transform(x_test)) == y_test))


def _cases() -> list[Any]:
    cases = []
    for name in pipeline_names():
        marks: list[Any] = [] if name in DEFAULT else [pytest.mark.slow]
        if name in UNSTABLE:
            marks.append(pytest.mark.xfail(reason=UNSTABLE[name], strict=False))
        cases.append(pytest.param(name, marks=marks))
    return cases


@pytest.mark.parametrize("name", _cases())
def test_rescaling_one_row_changes_accuracy_by_less_than_two_points(
    name: str, data: tuple[Any, ...]
) -> None:
    before = _accuracy(name, data, lambda x: x)
    after = _accuracy(name, data, _rescaled)
    assert before > 0.8, f"{name} does not learn these data ({before:.3f})"
    assert abs(after - before) < 0.02, f"{name}: {before:.3f} -> {after:.3f}"


def test_the_statistics_are_the_training_segments_and_travel_with_the_model(
    data: tuple[Any, ...], tmp_path: Path
) -> None:
    x, y, groups, x_test, _y = data
    model = build("minirocket", ROWS).fit(x, y, groups=groups)
    np.testing.assert_allclose(model.row_mean_, x.mean(axis=(0, 2)))
    np.testing.assert_allclose(model.row_scale_, x.std(axis=(0, 2)))
    expected = model.predict_confidence(x_test)[1]
    np.testing.assert_allclose(model.row_mean_, x.mean(axis=(0, 2)))  # predicting fits nothing
    sha = save_model(model, tmp_path / "model.skops")
    loaded = load_model(tmp_path / "model.skops", sha)
    np.testing.assert_array_equal(loaded.row_scale_, model.row_scale_)
    np.testing.assert_array_equal(loaded.predict_confidence(x_test)[1], expected)
    plain = build("minirocket", ROWS, standardise=False).fit(x, y, groups=groups)
    assert not hasattr(plain, "row_mean_")  # --param standardise=false: the rows as they come


def test_a_network_file_keeps_the_statistics(data: tuple[Any, ...], tmp_path: Path) -> None:
    x, y, groups, x_test, _y = data
    model = build("rocket-spectral", ROWS[:4]).fit(x[:, :4], y, groups=groups)
    sha = save_model(model, tmp_path / "model.safetensors")
    loaded = load_model(tmp_path / "model.safetensors", sha)
    np.testing.assert_array_equal(loaded.row_mean_, x[:, :4].mean(axis=(0, 2)))
    np.testing.assert_array_equal(
        loaded.predict_proba(x_test[:, :4]), model.predict_proba(x_test[:, :4])
    )
    assert save_model(loaded, tmp_path / "again.safetensors") == sha
