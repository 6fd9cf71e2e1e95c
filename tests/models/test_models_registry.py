"""The pipeline registry: names, configs from CLI strings, channel needs checked up front."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from terrainlog.features import MissingChannelsError
from terrainlog.models.declare import GENERIC_PARAMS
from terrainlog.models.registry import (
    PIPELINES,
    ParamError,
    make_config,
    make_pipeline,
    pipeline_names,
    pipeline_params,
    required_channels,
)

EXPECTED = {
    "sherpatt-svm",
    "alof-adaboost",
    "sailr-svm-puk",
    "minirocket",
    "multirocket-hydra",
    "quant",
    "rocket-fusion",
}
LEARNED = {
    "sailr-cnn",
    "sailr-cnn-all",
    "sailr-cnn-control",
    "resnet1d",
    "spectral-cnn",
    "rocket-spectral",
    "contrastive-attributes",
    "contrastive-ts2vec",
    "contrastive-lstm-ae",
    "contrastive-rocket",
    "contrastive-pca",
    "contrastive-lda",
}
PUPPY = {"puppy-lr", "puppy-elm", "puppy-rc", "puppy-rc-sfa", "puppy-sfa2"}


def test_names() -> None:
    assert set(pipeline_names()) == EXPECTED | LEARNED | PUPPY


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_the_parameters_are_the_estimator_parameters(name: str) -> None:
    spec = PIPELINES[name]
    model = spec.build(("taxels/f.normal_0",), {})
    params = set(inspect.signature(type(model).__init__).parameters) - {"self", "channel_names"}
    generic = set(GENERIC_PARAMS)  # every pipeline's, applied to X before the estimator
    assert set(make_config(name)) - generic == params == set(model.get_params()) - {"channel_names"}
    assert model.get_params()["channel_names"] == ("taxels/f.normal_0",)
    assert spec.summary and not spec.summary.startswith(name)


def test_strings_are_coerced_to_the_field_types() -> None:
    config = make_config(
        "sherpatt-svm",
        {"f1_gain": "0.01", "n_repeats": "5", "wheel_radius_m": "none", "validity": "pc"},
    )
    assert (config["f1_gain"], config["n_repeats"], config["wheel_radius_m"]) == (0.01, 5, None)
    assert make_config("sherpatt-svm", {"wheel_radius_m": "0.165"})["wheel_radius_m"] == 0.165
    assert make_config("minirocket", {"n_kernels": 500})["n_kernels"] == 500
    assert make_config("alof-adaboost", {"rate_hz": 200})["rate_hz"] == 200.0


def test_unknown_keys_and_bad_values_are_named() -> None:
    with pytest.raises(ParamError, match=r"sherpatt-svm: unknown parameter 'gain'; known: C, "):
        make_config("sherpatt-svm", {"gain": "1"})
    with pytest.raises(ParamError, match=r"quant: n_estimators must be int, got '2.5'"):
        make_config("quant", {"n_estimators": "2.5"})
    with pytest.raises(ParamError, match="validity must be one of"):
        make_config("sherpatt-svm", {"validity": "best"})
    with pytest.raises(ParamError, match="rate_hz must be positive"):
        make_config("alof-adaboost", {"rate_hz": "-1"})
    with pytest.raises(ParamError, match="n_kernels must be int, got True"):
        make_config("minirocket", {"n_kernels": True})
    with pytest.raises(ParamError, match="unknown pipeline 'svm'; known: sherpatt-svm"):
        make_pipeline("svm", ("a/b",))


def test_params_for_help() -> None:
    params = pipeline_params("sherpatt-svm")
    assert params["wheel_radius_m"] == ("float | None", None)
    assert params["validity"] == ("str", "wb")


def test_missing_channels_are_named_before_fitting() -> None:
    names = ("gnss/east", "odometry/position.x")
    assert not required_channels("sailr-svm-puk").satisfied_by(names)
    with pytest.raises(MissingChannelsError, match=r"taxels/\{name\}\.normal_\{i\}.*gnss/east"):
        make_pipeline("sailr-svm-puk", names)
    with pytest.raises(MissingChannelsError, match=r"wheels/\{name\}\.current"):
        make_pipeline("sherpatt-svm", names)
    assert required_channels("minirocket").satisfied_by(names)
    assert "any channel" in required_channels("quant").describe()


def test_fit_checks_the_channels_too() -> None:
    model = make_pipeline("sailr-svm-puk", ("taxels/f.normal_0",))
    model.set_params(channel_names=("wrench/f.force.z",))
    with pytest.raises(MissingChannelsError, match="normal_"):
        model.fit(np.zeros((4, 1, 10)), [0, 1, 0, 1])
