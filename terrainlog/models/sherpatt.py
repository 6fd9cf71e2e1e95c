"""SherpaTT's terrain classifier (seed 002): features, validity-index forward selection, SVM.

`ForwardSelectionSVC` is the seed's selection (section 3.3) on a feature table: rank the
features by a validity index (WB ascending, i.e. WB^-1 descending, or PC descending), then
walk the ranking and keep a feature only if the mean macro F1 of `n_repeats` linear SVMs
with it rises by more than `f1_gain` over the best so far. The repeats are fitted and scored
on internal splits of the training data only: folds of whole runs (`StratifiedGroupKFold`)
when `groups` are given, stratified 75/25 shuffles otherwise. `validity="intersection"` and
`"union"` run both rankings and combine their selections (the seed's Int(PC, WB) and
Un(PC, WB)). The final linear SVM (standardised features) is fitted on all training data.

`SherpaTTClassifier` is the whole pipeline on segments: `SherpaTTFeatures`, median
imputation of undefined values, then the selection and SVM.

The seed starts the walk from F1 = 60 % (its pseudo-code, line 03) on a two-class problem;
with more classes that floor can reject every feature, so `start_f1` defaults to 0.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, ClassifierMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.impute import SimpleImputer  # type: ignore[import-untyped,unused-ignore]
from sklearn.metrics import f1_score  # type: ignore[import-untyped,unused-ignore]
from sklearn.model_selection import (  # type: ignore[import-untyped,unused-ignore]
    ShuffleSplit,
    StratifiedGroupKFold,
    StratifiedShuffleSplit,
)
from sklearn.pipeline import Pipeline, make_pipeline  # type: ignore[import-untyped,unused-ignore]
from sklearn.preprocessing import StandardScaler  # type: ignore[import-untyped,unused-ignore]
from sklearn.svm import LinearSVC  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import (  # type: ignore[import-untyped,unused-ignore]
    check_is_fitted,
    column_or_1d,
    validate_data,
)

from terrainlog.features.segments import F64
from terrainlog.features.sherpatt import SherpaTTFeatures
from terrainlog.features.validity import pc_index, wb_index
from terrainlog.models.base import SegmentClassifier, check_labels
from terrainlog.models.declare import SEED, Param, one_of, positive

__all__ = ["VALIDITY", "ForwardSelectionSVC", "SherpaTTClassifier"]

VALIDITY = ("wb", "pc", "intersection", "union")

Split = tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]
CurvePoint = tuple[str, float, bool]


def _linear_svm(c: float, random_state: Any) -> Pipeline:
    return make_pipeline(
        StandardScaler(), LinearSVC(C=c, max_iter=10_000, random_state=random_state)
    )


def _usable(splits: Sequence[Split], y: npt.NDArray[Any]) -> list[Split]:
    return [(a, b) for a, b in splits if len(a) and len(b) and len(np.unique(y[a])) > 1]


def internal_splits(
    y: npt.NDArray[Any], groups: npt.NDArray[Any] | None, n: int, test_size: float, seed: Any
) -> list[Split]:
    """Train/test index pairs inside the training data: by run when groups are given."""
    dummy = np.zeros((len(y), 1))
    if groups is not None and len(np.unique(groups)) >= 2:
        folds = StratifiedGroupKFold(
            n_splits=min(n, len(np.unique(groups))), shuffle=True, random_state=seed
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # a class in fewer runs than folds
            usable = _usable(list(folds.split(dummy, y, groups)), y)
        if usable:
            return usable
    elif groups is not None:
        warnings.warn("groups holds one run only: selecting on shuffled splits", stacklevel=3)
    try:
        shuffles = StratifiedShuffleSplit(n_splits=n, test_size=test_size, random_state=seed)
        return _usable(list(shuffles.split(dummy, y)), y)
    except ValueError:  # a class too small to stratify
        plain = ShuffleSplit(n_splits=n, test_size=test_size, random_state=seed)
        return _usable(list(plain.split(dummy, y)), y)


class ForwardSelectionSVC(ClassifierMixin, BaseEstimator):  # type: ignore[misc]
    """The seed's greedy forward selection over a validity-index ranking, then a linear SVM.

    Learned: `validity_indices_` ({"wb": ..., "pc": ...} per input feature),
    `selected_` (column indices), `selected_features_` (their names),
    `selection_curve_` (feature, mean F1 with it, accepted) in the order tried, `svm_`.
    """

    def __init__(
        self,
        *,
        validity: str = "wb",
        f1_gain: float = 0.005,
        n_repeats: int = 3,
        start_f1: float = 0.0,
        C: float = 1.0,
        test_size: float = 0.25,
        random_state: Any = 0,
        feature_names: tuple[str, ...] | None = None,
    ) -> None:
        self.validity = validity
        self.f1_gain = f1_gain
        self.n_repeats = n_repeats
        self.start_f1 = start_f1
        self.C = C
        self.test_size = test_size
        self.random_state = random_state
        self.feature_names = feature_names

    def _check_params(self, n_features: int) -> list[str]:
        if self.validity not in VALIDITY:
            raise ValueError(
                f"validity must be one of {', '.join(VALIDITY)}; got {self.validity!r}"
            )
        if int(self.n_repeats) < 1:
            raise ValueError(f"n_repeats must be at least 1, got {self.n_repeats}")
        if not 0 < self.test_size < 1:
            raise ValueError(f"test_size must lie in (0, 1), got {self.test_size}")
        if self.feature_names is None:
            return [f"x{i}" for i in range(n_features)]
        if len(self.feature_names) != n_features:
            raise ValueError(
                f"feature_names has {len(self.feature_names)} names for {n_features} features"
            )
        return list(self.feature_names)

    def _mean_f1(
        self, X: F64, y: npt.NDArray[Any], columns: list[int], splits: list[Split]
    ) -> float:
        scores = []
        for train, test in splits:
            cols = np.asarray(columns, dtype=np.intp)
            svm = _linear_svm(self.C, self.random_state).fit(X[np.ix_(train, cols)], y[train])
            predicted = svm.predict(X[np.ix_(test, cols)])
            scores.append(f1_score(y[test], predicted, average="macro", zero_division=0))
        return float(np.mean(scores))

    def _walk(
        self,
        X: F64,
        y: npt.NDArray[Any],
        order: npt.NDArray[np.intp],
        splits: list[Split],
        names: list[str],
    ) -> tuple[list[int], list[CurvePoint]]:
        """The seed's pseudo-code: add each feature in turn, keep it if F1 rises enough."""
        selected: list[int] = []
        curve: list[CurvePoint] = []
        best = float(self.start_f1)
        for column in order.tolist():
            score = self._mean_f1(X, y, [*selected, column], splits)
            accepted = score - best > self.f1_gain
            if accepted:
                selected.append(column)
                best = score
            curve.append((names[column], score, accepted))
        if not selected:
            warnings.warn(
                f"no feature raised F1 by more than {self.f1_gain} over {self.start_f1}; "
                f"keeping the best-ranked one, {names[int(order[0])]}",
                stacklevel=3,
            )
            selected = [int(order[0])]
        return selected, curve

    def _orders(self, X: F64, y: npt.NDArray[Any]) -> dict[str, npt.NDArray[np.intp]]:
        wb, pc = wb_index(X, y), pc_index(X, y)
        self.validity_indices_ = {"wb": wb, "pc": pc}
        orders = {"wb": np.argsort(wb, kind="stable"), "pc": np.argsort(-pc, kind="stable")}
        wanted = ("wb", "pc") if self.validity in ("intersection", "union") else (self.validity,)
        return {k: orders[k] for k in wanted}

    def fit(self, X: object, y: object, groups: object = None) -> ForwardSelectionSVC:
        """Rank, select on internal splits of (X, y), then fit the SVM on the selection."""
        features, labels = validate_data(self, X, y, dtype=np.float64)
        names = self._check_params(features.shape[1])
        labels = check_labels(labels, len(features), type(self).__name__)
        runs = None if groups is None else np.asarray(column_or_1d(groups))
        splits = internal_splits(
            labels, runs, int(self.n_repeats), self.test_size, self.random_state
        )
        picks: list[list[int]] = []
        self.selection_curve_: list[CurvePoint] = []
        for order in self._orders(features, labels).values():
            chosen, curve = (
                self._walk(features, labels, order, splits, names) if splits else ([], [])
            )
            picks.append(chosen or list(range(features.shape[1])))
            self.selection_curve_ += curve
        if not splits:
            warnings.warn(
                "too few samples to split for selection: using every feature", stacklevel=2
            )
        self.selected_ = _combine(picks, self.validity)
        self.selected_features_ = [names[i] for i in self.selected_]
        self.svm_ = _linear_svm(self.C, self.random_state).fit(features[:, self.selected_], labels)
        self.classes_ = self.svm_.classes_
        return self

    def _selected(self, X: object) -> F64:
        check_is_fitted(self)
        features = validate_data(self, X, dtype=np.float64, reset=False)
        out: F64 = features[:, self.selected_]
        return out

    def predict(self, X: object) -> npt.NDArray[Any]:
        data = self._selected(X)
        out: npt.NDArray[Any] = self.svm_.predict(data)
        return out

    def decision_function(self, X: object) -> F64:
        data = self._selected(X)
        out: F64 = self.svm_.decision_function(data)
        return out


def _combine(picks: list[list[int]], validity: str) -> list[int]:
    if validity != "intersection":
        merged = [c for pick in picks for c in pick]
        return list(dict.fromkeys(merged))
    first, *rest = picks
    common = [c for c in first if all(c in other for other in rest)]
    if not common:
        warnings.warn("the WB and PC selections share no feature: using their union", stacklevel=3)
        return _combine(picks, "union")
    return common


class SherpaTTClassifier(SegmentClassifier):
    """sherpatt-svm: SherpaTT features, validity-index forward selection, linear SVM.

    After fit: `feature_names_` (every candidate feature), `selected_features_`,
    `selection_curve_` (feature, mean F1, accepted) and `validity_indices_`.
    """

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "validity": Param(
            str,
            "validity index ranking the features: wb, pc, intersection, union",
            one_of(*VALIDITY),
        ),
        "f1_gain": Param(float, "a feature must raise the mean macro-F1 by more than this"),
        "n_repeats": Param(int, "SVM fits (internal splits) per candidate feature", positive),
        "start_f1": Param(float, "macro-F1 the selection walk starts from (the seed: 0.6)"),
        "C": Param(float, "SVM penalty", positive),
        "wheel_radius_m": Param(
            float | None, "wheel radius R in m; sinkage features need it", positive
        ),
        "drive_joint": Param(str, "suffix naming wheel w's drive joint: joints/<w><drive_joint>"),
        "min_load_n": Param(float, "normal load |F_Z| in N under which friction is undefined"),
        "min_slip": Param(float, "slip |s| under which stiffness ratios are undefined"),
        "random_state": SEED,
    }

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        validity: str = "wb",
        f1_gain: float = 0.005,
        n_repeats: int = 3,
        start_f1: float = 0.0,
        C: float = 1.0,
        wheel_radius_m: float | None = None,
        drive_joint: str = "",
        min_load_n: float = 1.0,
        min_slip: float = 0.01,
        random_state: Any = 0,
    ) -> None:
        self.channel_names = channel_names
        self.validity = validity
        self.f1_gain = f1_gain
        self.n_repeats = n_repeats
        self.start_f1 = start_f1
        self.C = C
        self.wheel_radius_m = wheel_radius_m
        self.drive_joint = drive_joint
        self.min_load_n = min_load_n
        self.min_slip = min_slip
        self.random_state = random_state

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    def _check_params(self) -> None:
        super()._check_params()
        SherpaTTFeatures(self.channel_names, self.wheel_radius_m, self.drive_joint)._plan()

    def _make_model(self) -> Pipeline:
        features = SherpaTTFeatures(
            self.channel_names,
            self.wheel_radius_m,
            self.drive_joint,
            self.min_load_n,
            self.min_slip,
        )
        select = ForwardSelectionSVC(
            validity=self.validity,
            f1_gain=self.f1_gain,
            n_repeats=self.n_repeats,
            start_f1=self.start_f1,
            C=self.C,
            random_state=self.random_state,
        )
        return Pipeline(
            [
                ("features", features),
                ("impute", SimpleImputer(strategy="median", keep_empty_features=True)),
                ("select", select),
            ]
        )

    def _fit_model(
        self, model: Any, segments: F64, codes: npt.NDArray[np.intp], groups: Any
    ) -> None:
        features = model.named_steps["features"].fit(segments)
        table = model.named_steps["impute"].fit_transform(features.transform(segments))
        select = model.named_steps["select"]
        select.set_params(feature_names=tuple(features.get_feature_names_out().tolist()))
        select.fit(table, codes, groups=groups)

    def _after_fit(self) -> None:
        select = self.model_.named_steps["select"]
        self.feature_names_ = list(self.model_.named_steps["features"].get_feature_names_out())
        self.selected_features_ = list(select.selected_features_)
        self.selection_curve_ = list(select.selection_curve_)
        self.validity_indices_ = dict(select.validity_indices_)
