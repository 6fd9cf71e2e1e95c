"""Calibrated confidences: maps from a pipeline's class scores to probabilities that mean
what they say (of the segments given 0.8, about 80 % right).

`class_scores(model, X, n_classes)` gives a fitted pipeline's predicted class codes and its
log class scores over all `n_classes` of a dataset: the log of `predict_proba` for the
pipelines with probabilities, the log-softmax of the decision function (the decision values
up to a per-segment constant) for the SVM and ridge heads. A class the model never saw has
-inf.

`Calibrator(method)` is fitted on out-of-fold scores (never on the segments it will score):

- `temperature`: temperature scaling with a per-class bias (bias-corrected temperature
  scaling): p = softmax(u * (z - m) / s + b), with z the log scores, m their per-class mean
  and s their pooled per-class spread over the fitting segments (fixed, so that the fit is
  well conditioned whatever the scores' scale), u = 1 / T and b fitted by maximum
  likelihood (L-BFGS, analytic gradient). The bias can move a near tie to another
  class; the predicted class stays the model's all the same. Without m, s and b, scores
  that differ only by 1e-6 around an offset (a ridge readout whose softmax gives every
  segment 0.71123...) cannot be spread by a temperature; with them the offset goes into b
  and u stretches the 1e-6 differences to whatever the labels support.
- `isotonic`: top-label isotonic regression of "the predicted class is right" on the
  predicted class's softmax score (rank-based, so any spread works); the other classes
  share the rest in proportion to their scores.

A calibrator is plain data (`as_json`/`from_json`): a run records it beside its model, and
`predict` applies it. The predicted class stays the model's; its confidence becomes the
calibrated probability of that class.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["METHODS", "Calibrator", "class_scores", "softmax_rows"]

F64 = npt.NDArray[np.float64]
METHODS = ("none", "temperature", "isotonic")  # `train --calibrate`
_FLOOR = 1e-300
_RIDGE = 1e-9  # only against a drift along the bias direction softmax ignores


def softmax_rows(z: npt.ArrayLike) -> F64:
    """Row-wise softmax of log scores (-inf entries give 0)."""
    a = np.asarray(z, dtype=np.float64)
    peak = np.max(a, axis=1, keepdims=True)
    e = np.exp(a - np.where(np.isfinite(peak), peak, 0.0))
    out: F64 = e / e.sum(axis=1, keepdims=True)
    return out


def class_scores(model: Any, X: Any, n_classes: int) -> tuple[npt.NDArray[np.int64], F64]:
    """(predicted class codes, log class scores (segments, n_classes)) of a fitted pipeline
    whose labels are class codes 0..n_classes-1; classes it never saw get -inf."""
    from terrainlog.models.base import SegmentClassifier

    codes_seen = np.asarray(model.classes_, dtype=np.int64)
    own = type(model).predict_confidence is not SegmentClassifier.predict_confidence
    if not own and hasattr(model, "_codes_and_scores") and hasattr(model, "_checked"):
        inner, scores = model._codes_and_scores(model._checked(X))
        predicted = codes_seen[np.asarray(inner, dtype=np.intp)]
        scores = np.asarray(scores, dtype=np.float64)
    else:  # a pipeline with only predict_confidence: its confidence at the predicted class
        labels, confidence = model.predict_confidence(X)
        predicted = np.asarray(labels, dtype=np.int64)
        positions = np.searchsorted(codes_seen, predicted)
        c = np.clip(np.asarray(confidence, dtype=np.float64), 0.0, 1.0)
        rest = (1.0 - c) / max(len(codes_seen) - 1, 1)
        scores = np.repeat(rest[:, None], len(codes_seen), axis=1)
        scores[np.arange(len(c)), positions] = c
    out = np.full((len(predicted), n_classes), -np.inf)
    out[:, codes_seen] = np.log(np.clip(scores, _FLOOR, None))
    return predicted, out


def _standardise(z: F64) -> tuple[F64, float]:
    """The log scores' per-class means over their finite entries (0 for none) and their
    pooled spread about them (1 where they do not vary)."""
    finite = np.isfinite(z)
    filled = np.where(finite, z, 0.0)
    n = np.maximum(finite.sum(axis=0), 1)
    mean = filled.sum(axis=0) / n
    centred = np.where(finite, z - mean, 0.0)
    var = float((centred**2).sum() / max(int(finite.sum()), 1))
    spread = np.sqrt(var) if var > 0 else 1.0
    return mean, float(spread)


class Calibrator:
    """A fitted map from log class scores to calibrated probabilities (see the module)."""

    def __init__(self, method: str = "temperature") -> None:
        if method not in METHODS[1:]:
            raise ValueError(
                f"calibration method {method!r}: expected one of {', '.join(METHODS[1:])}"
            )
        self.method = method
        self.params: dict[str, Any] = {}

    @property
    def fitted(self) -> bool:
        return bool(self.params)

    def fit(self, log_scores: npt.ArrayLike, y: npt.ArrayLike) -> Calibrator:
        """Fit on out-of-fold log scores (segments, classes) and the true class codes; rows
        whose true class has no finite score (the model never saw it) are left out."""
        z = np.asarray(log_scores, dtype=np.float64)
        t = np.asarray(y, dtype=np.int64)
        usable = np.isfinite(z[np.arange(len(t)), t]) if len(t) else np.zeros(0, bool)
        z, t = z[usable], t[usable]
        if len(t) == 0:
            raise ValueError("Calibrator.fit: no segment to fit on")
        if self.method == "temperature":
            self.params = _fit_temperature(z, t)
        else:
            self.params = _fit_isotonic(z, t)
        self.params["segments"] = len(t)
        return self

    def probabilities(self, log_scores: npt.ArrayLike) -> F64:
        """Calibrated class probabilities (segments, classes), rows summing to 1."""
        if not self.fitted:
            raise ValueError("Calibrator: call fit first")
        z = np.asarray(log_scores, dtype=np.float64)
        if self.method == "temperature":
            p = self.params
            a = np.exp(p["log_u"]) * (z - np.asarray(p["mean"])) / p["spread"]
            return softmax_rows(a + np.asarray(p["bias"]))
        raw = softmax_rows(z)
        top = np.argmax(raw, axis=1)
        c = raw[np.arange(len(raw)), top]
        mapped = np.interp(c, self.params["x"], self.params["y"])
        others = raw.copy()
        others[np.arange(len(raw)), top] = 0.0
        rest = others.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(rest > 0, others / rest, 0.0)
        k = raw.shape[1]
        even = np.where(np.isfinite(z), 1.0, 0.0)
        even[np.arange(len(raw)), top] = 0.0
        even_sum = even.sum(axis=1, keepdims=True)
        share = np.where(rest > 0, share, even / np.maximum(even_sum, 1))
        out: F64 = share * (1.0 - mapped)[:, None]
        out[np.arange(len(raw)), top] = mapped if k > 1 else 1.0
        return out

    def confidence(self, log_scores: npt.ArrayLike, codes: npt.ArrayLike) -> F64:
        """The calibrated probability of each segment's predicted class `codes`."""
        p = self.probabilities(log_scores)
        out: F64 = p[np.arange(len(p)), np.asarray(codes, dtype=np.int64)]
        return out

    def as_json(self) -> dict[str, Any]:
        return {"method": self.method, **self.params}

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> Calibrator:
        out = cls(str(raw["method"]))
        out.params = {k: v for k, v in raw.items() if k != "method"}
        return out


def _fit_temperature(z: F64, t: npt.NDArray[np.int64]) -> dict[str, Any]:
    from scipy.optimize import minimize  # type: ignore[import-untyped,unused-ignore]

    mean, spread = _standardise(z)
    finite = np.isfinite(z)
    x = np.where(finite, (z - mean) / spread, 0.0)
    k = z.shape[1]
    onehot = np.zeros_like(x)
    onehot[np.arange(len(t)), t] = 1.0
    n = len(t)

    def loss(theta: F64) -> tuple[float, F64]:
        u, b = np.exp(theta[0]), theta[1:]
        a = np.where(finite, u * x + b, -np.inf)
        peak = a.max(axis=1, keepdims=True)
        log_p = a - peak - np.log(np.exp(a - peak).sum(axis=1, keepdims=True))
        nll = -float(log_p[np.arange(n), t].mean()) + _RIDGE * float(b @ b)
        diff = (np.where(finite, np.exp(log_p), 0.0) - onehot) / n
        grad = np.empty(k + 1)
        grad[0] = float((diff * x).sum()) * u
        grad[1:] = diff.sum(axis=0) + 2 * _RIDGE * b
        return nll, grad

    start = np.zeros(k + 1)
    bounds = [(-12.0, 12.0)] + [(None, None)] * k
    best = minimize(loss, start, jac=True, method="L-BFGS-B", bounds=bounds)
    theta = best.x if np.all(np.isfinite(best.x)) else start
    return {
        "log_u": float(theta[0]),
        "temperature": float(np.exp(-theta[0]) * spread),
        "bias": [float(v) for v in theta[1:]],
        "mean": [float(v) for v in mean],
        "spread": spread,
    }


def _fit_isotonic(z: F64, t: npt.NDArray[np.int64]) -> dict[str, Any]:
    from sklearn.isotonic import IsotonicRegression  # type: ignore[import-untyped,unused-ignore]

    raw = softmax_rows(z)
    top = np.argmax(raw, axis=1)
    c = raw[np.arange(len(raw)), top]
    right = (top == t).astype(np.float64)
    iso = IsotonicRegression(y_min=0.0, y_max=1.0, out_of_bounds="clip").fit(c, right)
    return {
        "x": [float(v) for v in iso.X_thresholds_],
        "y": [float(v) for v in iso.y_thresholds_],
    }
