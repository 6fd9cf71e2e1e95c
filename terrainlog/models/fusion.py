"""rocket-fusion: MiniRocket features fused with other feature blocks, the blocks and the
ridge penalty tuned on inner folds of the training runs only.

Four feature blocks are made from the segments, each row first standardised with the
training segments' mean and spread (`standardise`, the base class's; `standardise=false`
takes the rows as they come: when this pipeline was designed, standardising lowered
MiniRocket's run-wise accuracy on BorealTC from 0.858 to 0.836, but a row in other units
then outweighs the rest, see tests/models/test_models_standardised.py):

- `rocket`: aeon's MiniRocket features of the segments;
- `diff`: MiniRocket features of their first differences (another seed), as MultiRocket adds;
- `haptic`: ALoF's six haptic features per channel (seed 003);
- `moments`: mean, variance, skewness and kurtosis per channel (SherpaTT's equations 11-14).

Every block is standardised and weighted by 1/sqrt(its width), so a block's weight, not its
width, sets its share of the linear kernel. Which blocks join `rocket` and the ridge penalty
are chosen by macro-F1 on inner folds of the training data: grouped by run when the caller
passes the runs (3 folds), stratified otherwise. Candidates are scored with a kernel ridge
on the inner training part (one Cholesky solve per penalty), the winner is refitted as a
`RidgeClassifier` on all of the training data. Nothing outside the training data is seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from scipy.linalg import cho_factor, cho_solve  # type: ignore[import-untyped,unused-ignore]
from sklearn.base import BaseEstimator  # type: ignore[import-untyped,unused-ignore]
from sklearn.linear_model import RidgeClassifier  # type: ignore[import-untyped,unused-ignore]
from sklearn.metrics import f1_score  # type: ignore[import-untyped,unused-ignore]
from sklearn.model_selection import (  # type: ignore[import-untyped,unused-ignore]
    GroupKFold,
    StratifiedKFold,
)

from terrainlog.features.haptic import haptic_features
from terrainlog.features.moments import moments
from terrainlog.features.segments import F64
from terrainlog.models.base import SegmentClassifier
from terrainlog.models.declare import (
    JOBS_DOC,
    RATE_DOC,
    SEED,
    STANDARDISE,
    Check,
    Param,
    at_least,
    positive,
)
from terrainlog.models.rocket import MIN_SAMPLES

__all__ = [
    "ALPHAS",
    "BLOCKS",
    "FusionModel",
    "FusionParams",
    "RocketFusionClassifier",
    "blocks_problem",
]

BLOCKS = ("rocket", "diff", "haptic", "moments")
ALPHAS = tuple(float(a) for a in np.logspace(-3, 2, 6))


@dataclass(eq=False, repr=False, kw_only=True)
class FusionParams:
    """The parameters of rocket-fusion, which its classifier hands to the model it fits
    (dataclass fields, so each class's generated `__init__` is what `get_params` reads)."""

    rate_hz: float = 100.0
    n_kernels: int = 10_000
    blocks: str = "auto"
    inner_folds: int = 3
    n_jobs: int = 1
    random_state: Any = 0
    standardise: bool = True


@dataclass(eq=False, repr=False, kw_only=True)
class FusionModel(BaseEstimator, FusionParams):  # type: ignore[misc]
    """The fitted parts: the two MiniRockets, block scaling, the chosen ridge."""

    def fit(self, segments: F64, codes: npt.NDArray[np.intp], groups: Any = None) -> FusionModel:
        from aeon.transformations.collection.convolution_based import (  # type: ignore[import-untyped,unused-ignore]
            MiniRocket,
        )

        seed = self.random_state if isinstance(self.random_state, int) else 0
        self.rocket_ = MiniRocket(
            n_kernels=self.n_kernels, n_jobs=self.n_jobs, random_state=seed
        ).fit(segments)
        self.diff_rocket_ = MiniRocket(
            n_kernels=self.n_kernels, n_jobs=self.n_jobs, random_state=seed + 1
        ).fit(np.diff(segments, axis=2))
        blocks = self._blocks(segments)
        self.block_mean_ = {b: v.mean(axis=0) for b, v in blocks.items()}
        self.block_scale_ = {b: _spread(v) * np.sqrt(v.shape[1]) for b, v in blocks.items()}
        scaled = {b: self._scale(b, v) for b, v in blocks.items()}
        candidates = _candidates(self.blocks)
        scores = _inner_scores(scaled, codes, groups, candidates, self)
        if not scores:  # too few segments to tune: the simplest candidate, a middle penalty
            scores = {(candidates[0], 1.0): float("nan")}
        best = max(scores, key=lambda k: (scores[k], -len(k[0]), k[1]))  # ties: simpler, stiffer
        self.blocks_, self.alpha_ = best
        self.inner_scores_ = {f"{'+'.join(b)}@{a:g}": v for (b, a), v in scores.items()}
        features = np.hstack([scaled[b] for b in self.blocks_])
        self.ridge_ = RidgeClassifier(alpha=self.alpha_).fit(features, codes)
        return self

    def _blocks(self, segments: F64, only: tuple[str, ...] = BLOCKS) -> dict[str, F64]:
        out: dict[str, F64] = {}
        if "rocket" in only:
            out["rocket"] = np.asarray(self.rocket_.transform(segments), dtype=np.float64)
        if "diff" in only:
            changes = np.diff(segments, axis=2)
            out["diff"] = np.asarray(self.diff_rocket_.transform(changes), dtype=np.float64)
        if "haptic" in only:
            haptic = haptic_features(segments, self.rate_hz, 5.0).reshape(len(segments), -1)
            out["haptic"] = np.nan_to_num(haptic)
        if "moments" in only:
            out["moments"] = np.nan_to_num(moments(segments).reshape(len(segments), -1))
        return out

    def _scale(self, block: str, values: F64) -> F64:
        out: F64 = (values - self.block_mean_[block]) / self.block_scale_[block]
        return out

    def _features(self, segments: F64) -> F64:
        blocks = self._blocks(segments, self.blocks_)
        return np.hstack([self._scale(b, blocks[b]) for b in self.blocks_])

    def decision_function(self, segments: F64) -> F64:
        out: F64 = self.ridge_.decision_function(self._features(segments))
        return out

    def predict(self, segments: F64) -> npt.NDArray[np.intp]:
        out: npt.NDArray[np.intp] = self.ridge_.predict(self._features(segments))
        return out


def _spread(values: F64) -> F64:
    spread = values.std(axis=0)
    out: F64 = np.where(spread > 0, spread, 1.0)
    return out


def _candidates(blocks: str) -> list[tuple[str, ...]]:
    if blocks != "auto":
        chosen = tuple(b for b in BLOCKS if b in blocks.split("+"))
        return [chosen]
    extra = BLOCKS[1:]
    return [("rocket", *c) for n in range(len(extra) + 1) for c in combinations(extra, n)]


def _inner_splits(codes: npt.NDArray[np.intp], groups: Any, folds: int, seed: Any) -> list[Any]:
    """Inner folds: by run where runs are given, else stratified; none where a class has a
    single segment (then the simplest candidate is taken)."""
    if groups is not None and len(set(np.asarray(groups).tolist())) >= folds:
        return list(GroupKFold(n_splits=folds).split(codes, codes, groups))
    smallest = int(np.bincount(codes).min())
    if smallest < 2:
        return []
    folds = min(folds, smallest)
    splitter = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    return list(splitter.split(codes, codes))


def _inner_scores(
    scaled: dict[str, F64],
    codes: npt.NDArray[np.intp],
    groups: Any,
    candidates: list[tuple[str, ...]],
    model: FusionModel,
) -> dict[tuple[tuple[str, ...], float], float]:
    """Mean inner-fold macro-F1 of every (blocks, alpha), by kernel ridge per inner split."""
    n_classes = int(codes.max()) + 1
    targets = np.where(np.arange(n_classes)[None, :] == codes[:, None], 1.0, -1.0)
    scores: dict[tuple[tuple[str, ...], float], list[float]] = {}
    for train, test in _inner_splits(codes, groups, model.inner_folds, model.random_state):
        kernels = {}
        for block, values in scaled.items():
            part = values[train] - values[train].mean(axis=0)
            held = values[test] - values[train].mean(axis=0)
            kernels[block] = (part @ part.T, held @ part.T)
        y = targets[train]
        y_mean = y.mean(axis=0)
        for blocks in candidates:
            k_train = sum(kernels[b][0] for b in blocks)
            k_test = sum(kernels[b][1] for b in blocks)
            for alpha in ALPHAS:
                factor = cho_factor(k_train + alpha * np.eye(len(train)))
                decision = k_test @ cho_solve(factor, y - y_mean) + y_mean
                f1 = f1_score(codes[test], decision.argmax(axis=1), average="macro")
                scores.setdefault((blocks, alpha), []).append(float(f1))
    return {key: float(np.mean(values)) for key, values in scores.items()}


def blocks_problem(blocks: str) -> str | None:
    """What is wrong with a `blocks` setting, or None."""
    parts = blocks.split("+")
    if blocks == "auto" or ("rocket" in parts and not set(parts) - set(BLOCKS)):
        return None
    return f"blocks must be auto or rocket joined by + with diff, haptic, moments; got {blocks!r}"


def _blocks_ok(blocks: str) -> bool:
    return blocks_problem(blocks) is None


@dataclass(eq=False, repr=False, kw_only=True)
class RocketFusionClassifier(SegmentClassifier, FusionParams):
    """rocket-fusion: MiniRocket of the segments and of their differences, haptic and moment
    features; blocks and ridge penalty chosen on inner folds of the training runs.

    After fit: `blocks_` (the chosen blocks), `alpha_`, `inner_scores_` ({"blocks@alpha":
    mean inner macro-F1}).
    """

    channel_names: tuple[str, ...] = field(default=(), kw_only=False)

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "rate_hz": Param(float, RATE_DOC, positive),
        "n_kernels": Param(int, "MiniRocket features of each rocket block", positive),
        "blocks": Param(
            str,
            "auto (inner folds choose) or rocket joined by + with diff, haptic, moments",
            Check(_blocks_ok, "auto or rocket joined by + with diff, haptic, moments"),
        ),
        "inner_folds": Param(
            int, "inner folds of the training runs that choose blocks and penalty", at_least(2)
        ),
        "n_jobs": Param(int, JOBS_DOC),
        "standardise": STANDARDISE,
        "random_state": SEED,
    }
    # the differences are one sample shorter
    _tags: ClassVar[dict[str, Any]] = {"min_samples": MIN_SAMPLES + 1, "standardise": True}

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    def _make_model(self) -> FusionModel:
        params = self.get_params()
        del params["channel_names"]
        return FusionModel(**params)

    def _fit_model(
        self, model: Any, segments: F64, codes: npt.NDArray[np.intp], groups: Any
    ) -> None:
        model.fit(segments, codes, groups)

    def _after_fit(self) -> None:
        self.blocks_ = "+".join(self.model_.blocks_)
        self.alpha_ = float(self.model_.alpha_)
        self.inner_scores_ = dict(self.model_.inner_scores_)
