"""The torch-free base of terrainlog's learned (torch) pipelines.

A `LearnedClassifier` is a `SegmentClassifier` whose fitted `model_` is a
`terrainlog.models.torchnet.NetworkModel` (networks and numpy arrays). Importing this module,
or a pipeline module built on it, does not import torch: the network code
(`terrainlog.models.networks`) is imported when a pipeline is fitted or loaded.

`network_payload()` gives what `terrainlog.models.persist` writes for such a pipeline: a JSON
description (the estimator's class, its parameters, its fitted attributes, the networks'
configuration) and the numpy arrays (weights and statistics) that go into a safetensors
file; `from_network_payload` rebuilds the fitted pipeline from them without running any
code the file names: the file's estimator name must be a registered pipeline whose class is
tagged `learned` (the class's own registration, e.g. `sailr-cnn` for its variants too).
Confidences are the predicted class's softmax probability (averaged
over an ensemble's networks).

The parameters the pipelines share are fields of dataclass mixins (`NetworkParams`: the
rows, device, seed, learning rate and batch size of every one; `EarlyStopping`: AdamW with
early stopping on an inner run split, for the supervised ones). An estimator is a dataclass
too (`eq=False, repr=False, kw_only=True`: identity hashing and scikit-learn's repr kept),
so its generated `__init__` takes exactly its parameters and scikit-learn's `get_params`
reads them from that signature; an estimator declares its own parameters, and a shared one
again where its default differs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64
from terrainlog.models.augment import Augmentation, tiled
from terrainlog.models.base import SegmentClassifier
from terrainlog.models.declare import SEED, Check, Param, below_one, non_negative, positive

__all__ = [
    "EarlyStopping",
    "LearnedClassifier",
    "NetworkParams",
    "check_positive_integers",
    "labels_from_json",
    "labels_to_json",
    "learned_class",
    "seed_of",
]

_LABEL_KINDS = frozenset("biufUO")
DEVICES = ("auto", "cpu", "cuda")
DEVICE_DOC = "torch device: auto (CUDA when present, else CPU), cpu or cuda"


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


@dataclass(eq=False, repr=False, kw_only=True)
class NetworkParams:
    """The parameters of every learned pipeline: X's rows (`channel_names`, the only
    positional one), where the networks train, the seed, the learning rate and the batch."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "lr": Param(float, "AdamW's learning rate", positive),
        "batch_size": Param(int, "segments per mini-batch", positive),
        "device": Param(str, DEVICE_DOC, Check(lambda v: v in DEVICES, "auto, cpu or cuda")),
        "augment_copies": Param(
            int,
            "altered copies of each training segment when an augment_* strength is set",
            positive,
        ),
        "augment_gain": Param(
            float, "training copies' rows times a gain in 1 +- this (0: off)", non_negative
        ),
        "augment_jitter": Param(
            float,
            "training copies' Gaussian noise, in spreads of each row (0: off)",
            non_negative,
        ),
        "augment_warp": Param(
            float,
            "training copies' time warp, local speed 1 +- this (0: off)",
            non_negative,
            below_one,
        ),
        "augment_rotate": Param(
            float,
            "training copies' IMU axes rotated by up to this many degrees (0: off)",
            non_negative,
        ),
        "random_state": SEED,
    }

    channel_names: tuple[str, ...] = field(default=(), kw_only=False)
    lr: float = 1e-3
    batch_size: int = 64
    device: str = "auto"
    augment_copies: int = 1
    augment_gain: float = 0.0
    augment_jitter: float = 0.0
    augment_warp: float = 0.0
    augment_rotate: float = 0.0
    random_state: Any = 0


@dataclass(eq=False, repr=False, kw_only=True)
class EarlyStopping(NetworkParams):
    """The supervised pipelines' training: dropout, and epochs until the loss on an inner
    split of `val_fraction` of the runs has not fallen for `patience` epochs."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "dropout": Param(float, "dropout on the learned features", non_negative, below_one),
        "max_epochs": Param(int, "epochs at most", positive),
        "patience": Param(int, "epochs without a lower validation loss before stopping", positive),
        "val_fraction": Param(
            float, "share of the segments (whole runs) for early stopping", positive, below_one
        ),
    }

    dropout: float = 0.5
    max_epochs: int = 60
    patience: int = 10
    val_fraction: float = 0.2

    def _check_early_stopping(self) -> None:
        check_positive_integers(self, "batch_size", "max_epochs", "patience")
        if not 0 <= self.dropout < 1 or not 0 < self.val_fraction < 1:
            raise ValueError("dropout must be in [0, 1) and val_fraction in (0, 1)")


def check_positive_integers(estimator: object, *names: str) -> None:
    """A ValueError naming the first of the estimator's parameters `names` that is not a
    positive integer."""
    for name in names:
        value = getattr(estimator, name)
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")


class LearnedClassifier(SegmentClassifier):
    """Base of the torch pipelines: probabilities from a network model, saved as weights."""

    _tags: ClassVar[dict[str, Any]] = {"learned": True}
    _fitted_json: tuple[str, ...] = ()  # fitted attributes saved as JSON besides classes_

    def _methods(self) -> frozenset[str]:
        return frozenset({"predict_proba"})

    def _model_class(self) -> type:
        raise NotImplementedError

    def _model_settings(self) -> dict[str, Any]:
        """The parameters the network model needs (JSON-able), the seed an integer."""
        params: dict[str, Any] = dict(self.get_params())
        params["channel_names"] = list(params["channel_names"])
        params["random_state"] = seed_of(params.get("random_state"))
        return params

    def _after_fit(self) -> None:
        """The networks' training curves (`curves_`, one entry per network)."""
        self.curves_: list[dict[str, Any]] = self.model_.extra_json["curves"]

    def _make_model(self) -> Any:
        return self._model_class()(self._model_settings())

    def _augmentation(self) -> Augmentation:
        return Augmentation(
            copies=int(getattr(self, "augment_copies", 1)),
            gain=float(getattr(self, "augment_gain", 0.0)),
            jitter=float(getattr(self, "augment_jitter", 0.0)),
            warp=float(getattr(self, "augment_warp", 0.0)),
            rotate=float(getattr(self, "augment_rotate", 0.0)),
        )

    def _fit_model(
        self, model: Any, segments: F64, codes: npt.NDArray[np.intp], groups: Any
    ) -> None:
        """Fit the network model, on the training segments and, with an `augment_*`
        strength set, their altered copies (models.augment): drawn in X's units (a row
        standardisation undone first and redone after), each copy in its segment's run so
        that an inner split keeps a run's copies on the run's side."""
        augmentation = self._augmentation()
        if augmentation.active:
            mean: Any = getattr(self, "row_mean_", None)
            scale: Any = getattr(self, "row_scale_", None)
            raw = (
                segments if mean is None else segments * scale[None, :, None] + mean[None, :, None]
            )
            seed = seed_of(getattr(self, "random_state", 0))
            extra = augmentation.expand(raw, self.channel_names, seed)
            if mean is not None:
                extra = (extra - mean[None, :, None]) / scale[None, :, None]
            segments = np.concatenate([segments, extra], axis=0)
            codes = np.asarray(tiled(codes, augmentation.copies), dtype=np.intp)
            groups = None if groups is None else tiled(np.asarray(groups), augmentation.copies)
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
        if getattr(self, "per_log_", None) is not None:  # trained on per-log normalised X
            fitted["per_log_"] = str(self.per_log_)
        from terrainlog.models.registry import network_name

        meta = {"estimator": network_name(self), "params": params, "fitted": fitted}
        meta["model"] = model_meta
        if getattr(self, "row_mean_", None) is not None:  # the input standardisation
            arrays = {**arrays, "input.mean": self.row_mean_, "input.scale": self.row_scale_}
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
        if "per_log_" in fitted:
            estimator.per_log_ = str(fitted["per_log_"])
        if "input.mean" in arrays:  # absent in files saved before inputs were standardised
            estimator.row_mean_ = np.asarray(arrays["input.mean"], dtype=np.float64)
            estimator.row_scale_ = np.asarray(arrays["input.scale"], dtype=np.float64)
        model = estimator._model_class()(estimator._model_settings())
        model.restore(meta["model"], arrays)
        estimator.model_ = model
        return estimator


def learned_class(name: str) -> type[LearnedClassifier]:
    """The estimator class a network file names: a registered pipeline whose estimator is
    tagged `learned` (`registry.network_estimator`), nothing else."""
    from terrainlog.models.registry import network_estimator

    cls = network_estimator(name)
    if cls is None or not issubclass(cls, LearnedClassifier):
        raise ValueError(f"unknown network estimator {name!r}")
    return cls


def seed_of(random_state: Any) -> int:
    """An integer seed from a `random_state` parameter (None: 0)."""
    if random_state is None:
        return 0
    if isinstance(random_state, (int, np.integer)):
        return int(random_state)
    return int(np.random.RandomState(random_state).randint(0, 2**31 - 1))
