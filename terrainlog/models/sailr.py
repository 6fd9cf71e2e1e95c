"""SAIL-R's SVM baseline (seed 001): per-step features, [0, 1] scaling, SVM with a PUK kernel.

The Pearson VII universal kernel (Üstün et al., the kernel WEKA's SMO offers):

    K(x, y) = 1 / (1 + (2 ||x - y|| sqrt(2^(1/omega) - 1) / sigma)^2)^omega

The square root covers 2^(1/omega) - 1 only; with omega = 1 it is 1 and the kernel is the
Cauchy kernel 1 / (1 + (2 ||x - y|| / sigma)^2). WEKA scales attributes to [0, 1] before its
SMO, and so does this pipeline (`MinMaxScaler`).

`PUKSVC` is an SVM on a precomputed PUK Gram matrix: it keeps the (scaled) training features
to compute the kernel against new samples, so a fitted model is only arrays.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import cdist
from sklearn.base import BaseEstimator, ClassifierMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.impute import SimpleImputer  # type: ignore[import-untyped,unused-ignore]
from sklearn.pipeline import Pipeline  # type: ignore[import-untyped,unused-ignore]
from sklearn.preprocessing import MinMaxScaler  # type: ignore[import-untyped,unused-ignore]
from sklearn.svm import SVC  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import check_is_fitted, validate_data  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.segments import F64
from terrainlog.features.steps import StepFeatures
from terrainlog.models.base import SegmentClassifier, check_labels
from terrainlog.models.declare import RATE_DOC, SEED, Param, positive

__all__ = ["PUKSVC", "SailRClassifier", "puk_kernel"]


def puk_kernel(a: npt.ArrayLike, b: npt.ArrayLike, omega: float = 1.0, sigma: float = 1.0) -> F64:
    """The PUK Gram matrix between the rows of a (n, d) and b (m, d): (n, m)."""
    if not omega > 0 or not sigma > 0:
        raise ValueError(f"PUK needs omega > 0 and sigma > 0, got omega={omega}, sigma={sigma}")
    distance = cdist(np.atleast_2d(a), np.atleast_2d(b), metric="euclidean")
    scaled = 2.0 * distance * np.sqrt(2.0 ** (1.0 / omega) - 1.0) / sigma
    out: F64 = 1.0 / (1.0 + scaled**2) ** omega
    return out


class PUKSVC(ClassifierMixin, BaseEstimator):  # type: ignore[misc]
    """A C-SVM with the PUK kernel on 2D features (precomputed Gram matrices)."""

    def __init__(
        self,
        *,
        omega: float = 1.0,
        sigma: float = 1.0,
        C: float = 1.0,
        random_state: Any = 0,
    ) -> None:
        self.omega = omega
        self.sigma = sigma
        self.C = C
        self.random_state = random_state

    def fit(self, X: object, y: object) -> PUKSVC:
        features, labels = validate_data(self, X, y, dtype=np.float64)
        labels = check_labels(labels, len(features), type(self).__name__)
        gram = puk_kernel(features, features, self.omega, self.sigma)
        self.svc_ = SVC(C=self.C, kernel="precomputed", random_state=self.random_state)
        self.svc_.fit(gram, labels)
        self.X_fit_ = features
        self.classes_ = self.svc_.classes_
        return self

    def _gram(self, X: object) -> F64:
        check_is_fitted(self)
        features = validate_data(self, X, dtype=np.float64, reset=False)
        return puk_kernel(features, self.X_fit_, self.omega, self.sigma)

    def predict(self, X: object) -> npt.NDArray[Any]:
        data = self._gram(X)
        out: npt.NDArray[Any] = self.svc_.predict(data)
        return out

    def decision_function(self, X: object) -> F64:
        data = self._gram(X)
        out: F64 = self.svc_.decision_function(data)
        return out


class SailRClassifier(SegmentClassifier):
    """sailr-svm-puk: SAIL-R's per-step features, scaled to [0, 1], SVM with a PUK kernel.

    After fit: `feature_names_`.
    """

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "rate_hz": Param(float, RATE_DOC + "; of the resampled steps where resampled", positive),
        "drive_joint": Param(str, "suffix naming foot f's motor: joints/<f><drive_joint>"),
        "omega": Param(float, "PUK kernel's tailing factor", positive),
        "sigma": Param(float, "PUK kernel's width", positive),
        "C": Param(float, "SVM penalty", positive),
        "random_state": SEED,
    }

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        rate_hz: float = 100.0,
        drive_joint: str = "",
        omega: float = 1.0,
        sigma: float = 1.0,
        C: float = 1.0,
        random_state: Any = 0,
    ) -> None:
        self.channel_names = channel_names
        self.rate_hz = rate_hz
        self.drive_joint = drive_joint
        self.omega = omega
        self.sigma = sigma
        self.C = C
        self.random_state = random_state

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    def _check_params(self) -> None:
        super()._check_params()
        StepFeatures(self.channel_names, self.rate_hz, self.drive_joint)._channels()
        puk_kernel(np.zeros((1, 1)), np.zeros((1, 1)), self.omega, self.sigma)

    def _make_model(self) -> Pipeline:
        svm = PUKSVC(
            omega=self.omega,
            sigma=self.sigma,
            C=self.C,
            random_state=self.random_state,
        )
        return Pipeline(
            [
                ("features", StepFeatures(self.channel_names, self.rate_hz, self.drive_joint)),
                ("impute", SimpleImputer(strategy="median", keep_empty_features=True)),
                ("scale", MinMaxScaler()),
                ("svm", svm),
            ]
        )

    def _after_fit(self) -> None:
        self.feature_names_ = list(self.model_.named_steps["features"].get_feature_names_out())
