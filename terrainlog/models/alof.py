"""ALoF's haptic terrain classifier (seed 003): haptic features, one-vs-all AdaBoost on stumps.

`HapticFeatures` (six per channel row: std, max, min, mean, dominant frequency above 5 Hz,
spectral std), median imputation of undefined values, then
`OneVsRestClassifier(AdaBoostClassifier(DecisionTreeClassifier(max_depth=1)))`: one boosted
ensemble of decision stumps per class against the rest, the class with the highest score
winning, as in the seed.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from sklearn.ensemble import AdaBoostClassifier  # type: ignore[import-untyped,unused-ignore]
from sklearn.impute import SimpleImputer  # type: ignore[import-untyped,unused-ignore]
from sklearn.multiclass import OneVsRestClassifier  # type: ignore[import-untyped,unused-ignore]
from sklearn.pipeline import Pipeline  # type: ignore[import-untyped,unused-ignore]
from sklearn.tree import DecisionTreeClassifier  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.haptic import HapticFeatures
from terrainlog.features.segments import F64
from terrainlog.models.base import SegmentClassifier
from terrainlog.models.declare import RATE_DOC, SEED, Param, positive

__all__ = ["AlofClassifier"]


class AlofClassifier(SegmentClassifier):
    """alof-adaboost: ALoF's haptic features and one-vs-all AdaBoost on decision stumps.

    After fit: `feature_names_` and `feature_importances_` (the mean over the one-vs-all
    ensembles of each ensemble's normalised importances; sums to 1).
    """

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "rate_hz": Param(float, RATE_DOC, positive),
        "min_frequency_hz": Param(float, "the dominant frequency is searched above this, Hz"),
        "n_estimators": Param(int, "boosted stumps per class", positive),
        "learning_rate": Param(float, "AdaBoost's shrinkage of each stump", positive),
        "random_state": SEED,
    }

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        rate_hz: float = 100.0,
        min_frequency_hz: float = 5.0,
        n_estimators: int = 50,
        learning_rate: float = 1.0,
        random_state: Any = 0,
    ) -> None:
        self.channel_names = channel_names
        self.rate_hz = rate_hz
        self.min_frequency_hz = min_frequency_hz
        self.n_estimators = n_estimators
        self.learning_rate = learning_rate
        self.random_state = random_state

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function", "predict_proba"})

    def _check_params(self) -> None:
        super()._check_params()
        HapticFeatures(self.channel_names, self.rate_hz, self.min_frequency_hz)._check_params()

    def _make_model(self) -> Pipeline:
        boost = AdaBoostClassifier(
            estimator=DecisionTreeClassifier(max_depth=1),
            n_estimators=self.n_estimators,
            learning_rate=self.learning_rate,
            random_state=self.random_state,
        )
        return Pipeline(
            [
                (
                    "features",
                    HapticFeatures(self.channel_names, self.rate_hz, self.min_frequency_hz),
                ),
                ("impute", SimpleImputer(strategy="median", keep_empty_features=True)),
                ("classifier", OneVsRestClassifier(boost)),
            ]
        )

    def _after_fit(self) -> None:
        self.feature_names_ = list(self.model_.named_steps["features"].get_feature_names_out())
        per_class = [
            getattr(e, "feature_importances_", None)
            for e in self.model_.named_steps["classifier"].estimators_
        ]
        rows = [np.asarray(r, dtype=np.float64) for r in per_class if r is not None]
        importances: F64 = np.mean(rows, axis=0) if rows else np.zeros(len(self.feature_names_))
        self.feature_importances_ = importances
