"""Every registered pipeline on the synthetic segments of segment_data: learns, predicts in
the shapes scikit-learn promises, refuses bad input with clear errors."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from segment_data import CHANNELS, build, pipeline_params
from sklearn.base import clone


@pytest.mark.parametrize("name", pipeline_params())
def test_learns_well_above_chance(name: str, fitted: Any, train_test: tuple) -> None:  # type: ignore[type-arg]
    _x, _y, _g, x_test, y_test = train_test
    assert fitted(name).score(x_test, y_test) > 0.8  # chance: 1/3


@pytest.mark.parametrize("name", pipeline_params())
def test_prediction_shapes(name: str, fitted: Any, train_test: tuple) -> None:  # type: ignore[type-arg]
    model, x_test = fitted(name), train_test[3]
    assert model.classes_.tolist() == ["t0", "t1", "t2"]
    assert set(model.predict(x_test)) <= set(model.classes_)
    np.testing.assert_array_equal(
        model.predict(x_test), model.predict(x_test.reshape(len(x_test), -1))
    )
    if hasattr(model, "predict_proba"):
        proba = model.predict_proba(x_test)
        assert proba.shape == (len(x_test), 3)
        np.testing.assert_allclose(proba.sum(axis=1), 1.0)
        np.testing.assert_array_equal(model.classes_[proba.argmax(axis=1)], model.predict(x_test))
    if hasattr(model, "decision_function"):
        assert model.decision_function(x_test).shape == (len(x_test), 3)


def test_reports_of_the_feature_pipelines(fitted: Any) -> None:
    sherpa = fitted("sherpatt-svm")
    assert sherpa.selected_features_ and set(sherpa.selected_features_) <= set(
        sherpa.feature_names_
    )
    assert len(sherpa.selection_curve_) == len(sherpa.feature_names_)
    assert {n for n, _f1, ok in sherpa.selection_curve_ if ok} == set(sherpa.selected_features_)
    assert sherpa.validity_indices_["wb"].shape == (len(sherpa.feature_names_),)
    alof = fitted("alof-adaboost")
    assert alof.feature_importances_.shape == (6 * len(CHANNELS),)
    assert alof.feature_importances_.sum() == pytest.approx(1.0)
    assert len(fitted("sailr-svm-puk").feature_names_) > 10


@pytest.mark.parametrize("name", ["sherpatt-svm", "alof-adaboost", "sailr-svm-puk", "quant"])
def test_refitting_a_clone_gives_the_same_model(name: str, fitted: Any, train_test: tuple) -> None:  # type: ignore[type-arg]
    x, y, groups, x_test, _yt = train_test
    again = clone(fitted(name)).fit(x, y, groups=groups)
    np.testing.assert_array_equal(again.predict(x_test), fitted(name).predict(x_test))


@pytest.mark.parametrize("name", pipeline_params())
def test_one_class_is_refused(name: str, train_test: tuple) -> None:  # type: ignore[type-arg]
    x = train_test[0]
    with pytest.raises(ValueError, match=r"only one class \('t0'\)"):
        build(name).fit(x[:10], ["t0"] * 10)


@pytest.mark.parametrize("name", pipeline_params())
def test_wrong_shapes_are_refused(name: str, fitted: Any, train_test: tuple) -> None:  # type: ignore[type-arg]
    x, y = train_test[0], train_test[1]
    model = build(name)
    with pytest.raises(
        ValueError, match=f"X has 12 channel rows, but channel_names names {len(CHANNELS)}"
    ):
        model.fit(x[:, :12], y)
    with pytest.raises(ValueError, match="not a multiple of its 13 channel_names"):
        model.fit(x.reshape(len(x), -1)[:, :-1], y)
    with pytest.raises(
        ValueError, match=r"must be \(segments, channels, samples\), got shape \(120, 13, 64, 1\)"
    ):
        model.fit(x[..., None], y)
    with pytest.raises(ValueError, match="X has 120 segments but y has 119 labels"):
        model.fit(x, y[:-1])
    if name.startswith("puppy-"):  # per-step models take runs of any length once fitted
        assert len(fitted(name).predict(x[:, :, :32])) == len(x)
        with pytest.raises(ValueError, match="832"):  # but a flattened X keeps its length
            fitted(name).predict(x[:, :, :32].reshape(len(x), -1))
    else:
        with pytest.raises(ValueError, match="is expecting 832 features as input"):
            fitted(name).predict(x[:, :, :32])
    with pytest.raises(ValueError, match="Input (X )?contains NaN"):
        fitted(name).predict(np.where(x > 70, np.nan, x))
    with pytest.raises(ValueError, match="groups has 3 entries but y has 120"):
        model.fit(x, y, groups=[1, 2, 3])
