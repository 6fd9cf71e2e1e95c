"""The torch-free base of terrainlog's learned (torch) pipelines.

A `LearnedClassifier` is a `SegmentClassifier` whose fitted `model_` is a
`terrainlog.models.torchnet.NetworkModel` (networks and numpy arrays). Importing this module,
or a pipeline module built on it, does not import torch: the network code
(`terrainlog.models.networks`) is imported when a pipeline is fitted or loaded.

`network_payload()` gives what `terrainlog.models.persist` writes for such a pipeline: a JSON
description (the estimator's class, its parameters, its fitted attributes, the networks'
configuration) and the numpy arrays (weights and statistics) that go into a safetensors
file; `from_network_payload` rebuilds the fitted pipeline from them without running any
code the file names. Confidences are the predicted class's softmax probability (averaged
over an ensemble's networks).
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64
from terrainlog.models.base import SegmentClassifier

__all__ = [
    "LEARNED_ESTIMATORS",
    "LearnedClassifier",
    "labels_from_json",
    "labels_to_json",
    "learned_class",
    "seed_of",
]

# The only estimator classes a network file may name (module, class).
LEARNED_ESTIMATORS: dict[str, tuple[str, str]] = {
    "sailr-cnn": ("terrainlog.models.sailr_cnn", "SailRCNNClassifier"),
    "resnet1d": ("terrainlog.models.resnet", "ResNetClassifier"),
    "spectral-cnn": ("terrainlog.models.spectral", "SpectralCNNClassifier"),
    "rocket-spectral": ("terrainlog.models.hybrid", "RocketSpectralClassifier"),
    "contrastive-attributes": (
        "terrainlog.models.contrastive",
        "ContrastiveAttributesClassifier",
    ),
}

_LABEL_KINDS = frozenset("biufUO")


def labels_to_json(values: npt.NDArray[Any]) -> dict[str, Any]:
    """Class labels as JSON: their values and numpy dtype."""
    if values.dtype.kind not in _LABEL_KINDS:
        raise ValueError(f"class labels of dtype {values.dtype} cannot be saved")
    items = values.tolist()
    if values.dtype.kind == "O" and not all(isinstance(v, (str, int, float)) for v in items):
        raise ValueError("class labels must be strings or numbers to be saved")
    return {"dtype": values.dtype.str if values.dtype.kind != "O" else "object", "values": items}


def labels_from_json(raw: dict[str, Any]) -> npt.NDArray[Any]:
    """The labels `labels_to_json` wrote (only plain dtypes are accepted)."""
    dtype = np.dtype(object) if raw["dtype"] == "object" else np.dtype(str(raw["dtype"]))
    if dtype.kind not in _LABEL_KINDS:
        raise ValueError(f"class labels of dtype {dtype} are not accepted")
    values = raw["values"]
    if not isinstance(values, list) or not all(isinstance(v, (str, int, float)) for v in values):
        raise ValueError("class labels must be a list of strings or numbers")
    return np.asarray(values, dtype=dtype)


class LearnedClassifier(SegmentClassifier):
    """Base of the torch pipelines: probabilities from a network model, saved as weights."""

    registry_name = ""  # the key of LEARNED_ESTIMATORS
    _fitted_json: tuple[str, ...] = ()  # fitted attributes saved as JSON besides classes_

    def _methods(self) -> frozenset[str]:
        return frozenset({"predict_proba"})

    def _model_class(self) -> type:
        raise NotImplementedError

    def _model_settings(self) -> dict[str, Any]:
        """The parameters the network model needs (JSON-able)."""
        params: dict[str, Any] = dict(self.get_params())
        params["channel_names"] = list(params["channel_names"])
        return params

    def _make_model(self) -> Any:
        return self._model_class()(self._model_settings())

    def _fit_model(
        self, model: Any, segments: F64, codes: npt.NDArray[np.intp], groups: Any
    ) -> None:
        model.fit(segments, self._targets(codes), groups)

    def _targets(self, codes: npt.NDArray[np.intp]) -> dict[str, npt.NDArray[np.intp]]:
        return {"terrain": codes}

    # persistence --------------------------------------------------------------------------
    def network_payload(self) -> tuple[dict[str, Any], dict[str, npt.NDArray[Any]]]:
        """(JSON description, numpy arrays) of this fitted pipeline."""
        model_meta, arrays = self.model_.payload()
        params = self.get_params()
        params["channel_names"] = list(params["channel_names"])
        fitted = {name: getattr(self, name) for name in self._fitted_json}
        fitted["classes_"] = labels_to_json(np.asarray(self.classes_))
        fitted["n_features_in_"] = int(self.n_features_in_)
        fitted["n_timepoints_"] = int(self.n_timepoints_)
        meta = {"estimator": self.registry_name, "params": params, "fitted": fitted}
        meta["model"] = model_meta
        return meta, arrays

    @classmethod
    def from_network_payload(
        cls, meta: dict[str, Any], arrays: dict[str, npt.NDArray[Any]]
    ) -> LearnedClassifier:
        """The fitted pipeline `network_payload` described."""
        params = dict(meta["params"])
        params["channel_names"] = tuple(str(n) for n in params["channel_names"])
        estimator = cls(**params)
        fitted = dict(meta["fitted"])
        estimator.classes_ = labels_from_json(fitted.pop("classes_"))
        estimator.n_features_in_ = int(fitted.pop("n_features_in_"))
        estimator.n_timepoints_ = int(fitted.pop("n_timepoints_"))
        for name in cls._fitted_json:
            setattr(estimator, name, fitted[name])
        model = estimator._model_class()(estimator._model_settings())
        model.restore(meta["model"], arrays)
        estimator.model_ = model
        return estimator


def learned_class(name: str) -> type[LearnedClassifier]:
    """The estimator class a network file names, from `LEARNED_ESTIMATORS` only."""
    where = LEARNED_ESTIMATORS.get(name)
    if where is None:
        raise ValueError(f"unknown network estimator {name!r}")
    cls: type[LearnedClassifier] = getattr(importlib.import_module(where[0]), where[1])
    return cls


def seed_of(random_state: Any) -> int:
    """An integer seed from a `random_state` parameter (None: 0)."""
    if random_state is None:
        return 0
    if isinstance(random_state, (int, np.integer)):
        return int(random_state)
    return int(np.random.RandomState(random_state).randint(0, 2**31 - 1))
