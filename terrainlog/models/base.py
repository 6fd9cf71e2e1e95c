"""The common shape of terrainlog's pipelines: a classifier of segments with named rows.

A `SegmentClassifier` takes X shaped (segments, channels, samples), one row per name of its
`channel_names`, or the same flattened channel-major to (segments, channels * samples). It
checks X and y, encodes the labels, builds its inner model (usually a scikit-learn
`Pipeline` of a feature transformer and a classifier) and fits it. Subclasses say which
model (`_make_model`) and how to fit it (`_fit_model`, which gets the run ids `groups` when
the caller passes them).

Every pipeline gives a confidence for each prediction (`predict_confidence`), in [0, 1]:
the probability of the predicted class where the model has probabilities (`predict_proba`:
ALoF's AdaBoost, QUANT's trees), otherwise the softmax of the decision function taken at the
predicted class (ridge readouts of the rockets and rocket-fusion, the SVMs of SherpaTT and
SAIL-R): exp(d_k) / sum_j exp(d_j), where a two-class score d of the second class counts as
(-d, d). The softmax is a ranking score that orders segments from least to most certain, not
a calibrated probability.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, ClassifierMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.pipeline import Pipeline  # type: ignore[import-untyped,unused-ignore]
from sklearn.preprocessing import LabelEncoder  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.metaestimators import available_if  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.multiclass import check_classification_targets  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import (  # type: ignore[import-untyped,unused-ignore]
    check_is_fitted,
    column_or_1d,
)

from terrainlog.features.channels import check_channel_names
from terrainlog.features.segments import F64, as_segments, check_n_features
from terrainlog.models.declare import Param, get_tags, validate_params

__all__ = ["SegmentClassifier", "check_labels", "softmax_scores"]


def check_labels(y: object, n_samples: int, who: str) -> npt.NDArray[Any]:
    """y as a 1D array of class labels, one per segment, with at least two classes."""
    if y is None:
        raise ValueError(f"{who} requires y to be passed, but the target y is None")
    labels = column_or_1d(y, warn=True)
    check_classification_targets(labels)
    if len(labels) != n_samples:
        raise ValueError(f"{who}: X has {n_samples} segments but y has {len(labels)} labels")
    classes = np.unique(labels)
    if len(classes) < 2:
        raise ValueError(
            f"{who}: y has only one class ({classes.tolist()[0]!r}); "
            "a classifier needs at least two"
        )
    out: npt.NDArray[Any] = labels
    return out


def softmax_scores(decision: npt.ArrayLike, n_classes: int) -> F64:
    """Softmax of a decision function, (segments, n_classes), rows summing to 1; a 1D
    two-class score d of the second class is taken as the columns (-d, d)."""
    scores = np.asarray(decision, dtype=np.float64)
    if scores.ndim == 1:
        scores = np.stack([-scores, scores], axis=1)
    if scores.shape[1] != n_classes:
        raise ValueError(f"decision function has {scores.shape[1]} columns for {n_classes} classes")
    shifted = np.exp(scores - scores.max(axis=1, keepdims=True))
    out: F64 = shifted / shifted.sum(axis=1, keepdims=True)
    return out


def _offers(method: str) -> Callable[[Any], bool]:
    def check(self: SegmentClassifier) -> bool:
        return method in self._methods()

    return check


class SegmentClassifier(ClassifierMixin, BaseEstimator):  # type: ignore[misc]
    """Base of the pipelines: checks X and y, then fits the model `_make_model` builds."""

    channel_names: tuple[str, ...]
    # Parameters (name -> Param(type, doc, *checks)) and capabilities, merged along the MRO
    # by `terrainlog.models.declare.parameter_specs` and `get_tags` (see that module).
    _parameter_constraints: ClassVar[dict[str, Param]] = {}
    _tags: ClassVar[dict[str, Any]] = {}

    @classmethod
    def get_tags(cls) -> dict[str, Any]:
        """The pipeline's capability tags (`per_step`, `min_samples`, `learned`,
        `standardise`), merged along the MRO."""
        return get_tags(cls)

    def _methods(self) -> frozenset[str]:
        """Which of decision_function and predict_proba the model offers (subclasses)."""
        return frozenset()

    def _make_model(self) -> Any:
        raise NotImplementedError

    def _fit_model(
        self, model: Any, segments: F64, codes: npt.NDArray[np.intp], groups: Any
    ) -> None:
        model.fit(segments, codes)

    def _check_params(self) -> None:
        """Raise a ValueError for a bad parameter: the declared checks (`ParamError`), then
        those subclasses add."""
        check_channel_names(self.channel_names)
        validate_params(self)

    def _segments(self, X: object) -> F64:
        given = getattr(self, "input_channel_names_", None)
        if given is not None:  # fitted on some of X's rows (channel selection): read those
            full = as_segments(X, len(given), type(self).__name__)
            picked: F64 = full[:, [list(given).index(n) for n in self.channel_names], :]
            return picked
        return as_segments(X, len(self.channel_names), type(self).__name__)

    def _prepare(self, segments: F64) -> F64:
        """Segments shorter than `min_samples` repeated at their last sample up to it."""
        short = int(self.get_tags()["min_samples"]) - segments.shape[2]
        if short <= 0:
            return segments
        padded: F64 = np.pad(segments, ((0, 0), (0, 0), (0, short)), mode="edge")
        return padded

    def fit(self, X: object, y: object, groups: object = None) -> SegmentClassifier:
        """Fit on X (segments, channels, samples) and labels y; `groups` are run ids."""
        self._check_params()
        self.__dict__.pop("input_channel_names_", None)  # see channel_select.restrict
        segments = self._segments(X)
        labels = check_labels(y, len(segments), type(self).__name__)
        runs = None if groups is None else np.asarray(column_or_1d(groups))
        if runs is not None and len(runs) != len(labels):
            raise ValueError(f"groups has {len(runs)} entries but y has {len(labels)}")
        self.n_features_in_ = segments.shape[1] * segments.shape[2]
        self.n_timepoints_ = segments.shape[2]
        encoder = LabelEncoder().fit(labels)
        self.classes_ = encoder.classes_
        self._fit_standardiser(segments)
        model = self._make_model()
        prepared = self._prepare(self._standardised(segments))
        self._fit_model(model, prepared, encoder.transform(labels), runs)
        self.model_ = model
        self._after_fit()
        return self

    def _after_fit(self) -> None:
        """Copy what reports need from the fitted model (subclasses)."""

    def _fit_standardiser(self, segments: F64) -> None:
        """Where the pipeline is tagged `standardise` (and its `standardise` parameter, if it
        has one, is true): each row's mean and spread over the training segments and samples
        (`row_mean_`, `row_scale_`; a constant row keeps scale 1), which `_standardised`
        applies before the model sees X, in fit and in every prediction."""
        for name in ("row_mean_", "row_scale_"):
            self.__dict__.pop(name, None)
        if not self.get_tags()["standardise"] or not getattr(self, "standardise", True):
            return
        mean: F64 = segments.mean(axis=(0, 2))
        spread: F64 = segments.std(axis=(0, 2))
        floor = 1e-12 * np.maximum(np.abs(mean), 1.0)
        self.row_mean_ = mean
        self.row_scale_ = np.where(spread > floor, spread, 1.0)

    def _standardised(self, segments: F64) -> F64:
        """X's rows standardised with the training statistics; unchanged for a pipeline that
        does not standardise (and for a model saved before it did: no statistics)."""
        mean = getattr(self, "row_mean_", None)
        if mean is None:
            return segments
        out: F64 = (segments - mean[None, :, None]) / self.row_scale_[None, :, None]
        return out

    def _checked(self, X: object) -> F64:
        check_is_fitted(self)
        segments = self._segments(X)
        check_n_features(segments, self.n_features_in_, type(self).__name__)
        return self._prepare(self._standardised(segments))

    def predict(self, X: object) -> npt.NDArray[Any]:
        """The class of each segment."""
        segments = self._checked(X)
        codes = np.asarray(self.model_.predict(segments), dtype=np.intp)
        out: npt.NDArray[Any] = self.classes_[codes]
        return out

    @available_if(_offers("decision_function"))  # type: ignore[untyped-decorator]
    def decision_function(self, X: object) -> F64:
        """Scores per class (or, for two classes, of the second) where the model has them."""
        segments = self._checked(X)
        return self._decision(self.model_, segments)

    @available_if(_offers("predict_proba"))  # type: ignore[untyped-decorator]
    def predict_proba(self, X: object) -> F64:
        """Probability of each class, columns in `classes_` order, where the model has them."""
        segments = self._checked(X)
        out: F64 = self.model_.predict_proba(segments)
        return out

    def predict_confidence(self, X: object) -> tuple[npt.NDArray[Any], F64]:
        """The class of each segment and the confidence of that prediction, in [0, 1]: the
        predicted class's probability, or the softmax of the decision function at it."""
        segments = self._checked(X)
        codes, scores = self._codes_and_scores(segments)
        confidence: F64 = scores[np.arange(len(codes)), codes]
        out: npt.NDArray[Any] = self.classes_[codes]
        return out, confidence

    def confidence_method(self) -> str:
        """How `predict_confidence` scores: "probability" or "softmax"."""
        return "probability" if "predict_proba" in self._methods() else "softmax"

    def _codes_and_scores(self, segments: F64) -> tuple[npt.NDArray[np.intp], F64]:
        """Predicted class codes and per-class scores summing to 1, transforming once where
        the model is a scikit-learn Pipeline."""
        model, data = self.model_, segments
        if isinstance(model, Pipeline) and len(model.steps) > 1:
            model, data = model[-1], model[:-1].transform(segments)
        codes = np.asarray(model.predict(data), dtype=np.intp)
        if self.confidence_method() == "probability":
            return codes, np.asarray(model.predict_proba(data), dtype=np.float64)
        return codes, softmax_scores(self._decision(model, data), len(self.classes_))

    def _decision(self, model: Any, data: Any) -> F64:
        """The decision function of `model` (the fitted model or its final step) on `data`."""
        out: F64 = model.decision_function(data)
        return out

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = False
        tags.input_tags.three_d_array = True
        return tags
