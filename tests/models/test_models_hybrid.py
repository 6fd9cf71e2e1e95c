"""rocket-spectral on the synthetic segments: its probabilities are the fusion of its two
parts by the weight it chose on held-out runs, the chosen pair is the best on those runs,
and its two parts are what minirocket and spectral-cnn fit on every training segment
(refit) or on the inner training runs (refit=False), its rows standardised first."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from segment_data import build

from terrainlog.models.base import softmax_scores
from terrainlog.models.network_models import (
    FUSION_TEMPERATURES,
    FUSION_WEIGHTS,
    choose_fusion,
    fused,
)
from terrainlog.models.torchnet import inner_split


def test_probabilities_are_the_chosen_fusion(fitted: Any, train_test: tuple[Any, ...]) -> None:
    model = fitted("rocket-spectral")
    x_test = train_test[3]
    assert model.fusion_weight_ in FUSION_WEIGHTS and model.temperature_ in FUSION_TEMPERATURES
    inner = model.model_
    network = inner._spectral().predict_proba(model._checked(x_test))
    decision = inner._decision(model._checked(x_test))
    ridge = softmax_scores(model.temperature_ * decision, len(model.classes_))
    expected = model.fusion_weight_ * network + (1 - model.fusion_weight_) * ridge
    np.testing.assert_allclose(model.predict_proba(x_test), expected, rtol=1e-12)
    accuracy = model.inner_accuracy_
    assert accuracy["fused"] >= max(accuracy["network"], accuracy["ridge"]) - 1e-12


def _parts_match(model: Any, x: Any, y: Any, groups: Any, x_test: Any) -> None:
    """model's parts are minirocket and spectral-cnn fitted on (x, y, groups), standardised
    with the statistics of every training segment (the model's `row_mean_`, `row_scale_`)."""
    x, x_test = model._standardised(x), model._standardised(x_test)
    rocket = build("minirocket", n_kernels=500, standardise=False).fit(x, y)  # float32: atol
    np.testing.assert_allclose(
        model.model_._decision(x_test), rocket.decision_function(x_test), atol=1e-5
    )
    spectral = build("spectral-cnn", bin_pool=2).fit(x, y, groups=groups)
    np.testing.assert_array_equal(
        model.model_._spectral().predict_proba(x_test), spectral.predict_proba(x_test)
    )


def test_refit_parts_are_minirocket_and_spectral_cnn_on_every_segment(
    fitted: Any, train_test: tuple[Any, ...]
) -> None:
    x, y, groups, x_test, _y_test = train_test
    _parts_match(fitted("rocket-spectral"), x, y, groups, x_test)


def test_without_refit_the_parts_are_those_of_the_inner_training_runs(
    fitted: Any, train_test: tuple[Any, ...]
) -> None:
    x, y, groups, x_test, _y_test = train_test
    refitted = fitted("rocket-spectral")
    model = build("rocket-spectral", refit=False).fit(x, y, groups=groups)
    assert (model.fusion_weight_, model.temperature_) == (
        refitted.fusion_weight_,
        refitted.temperature_,
    )  # the pair is chosen before the refit
    rows, _held = inner_split(np.searchsorted(model.classes_, y), groups, 0.2, 0)
    _parts_match(model, x[rows], y[rows], groups[rows], x_test)


def test_choose_fusion_takes_the_best_pair_and_breaks_ties() -> None:
    codes = np.array([0, 1, 1, 0])
    network = np.array([[0.9, 0.1], [0.6, 0.4], [0.2, 0.8], [0.6, 0.4]])
    decision = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, 1.0]])
    accuracy, weight, temperature = choose_fusion(network, decision, codes)
    best = max(
        float((fused(network, decision, w, t).argmax(1) == codes).mean())
        for w in FUSION_WEIGHTS
        for t in FUSION_TEMPERATURES
    )
    assert accuracy == best
    assert float((fused(network, decision, weight, temperature).argmax(1) == codes).mean()) == best
    agreeing = np.array([[0.9, 0.1], [0.1, 0.9], [0.2, 0.8], [0.8, 0.2]])
    assert choose_fusion(agreeing, decision * 0 + [[1, -1], [-1, 1], [-1, 1], [1, -1]], codes) == (
        pytest.approx(1.0),
        0.5,
        30.0,
    )  # every pair right: the w nearest 0.5, then the higher T
