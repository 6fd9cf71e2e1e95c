"""Baselines from aeon that users would pick instead: MiniRocket, MultiRocket-Hydra, QUANT.

- `MiniRocketPipeline` (minirocket): aeon's `MiniRocket` transform, features scaled (no
  centring) and a `RidgeClassifierCV` head over ten alphas from 1e-3 to 1e3, the head aeon's
  own MiniRocket classifier uses;
- `MultiRocketHydraPipeline` (multirocket-hydra): aeon's `MultiRocketHydraClassifier`
  (Hydra and MultiRocket features, ridge head; its decision function is the head's, on the
  features aeon's `_predict` makes); needs torch;
- `QuantPipeline` (quant): aeon's `QUANTClassifier` (interval quantiles, extra trees);
  needs torch.

Segments shorter than 9 samples (the rockets' kernel length) are padded with their last
sample. aeon compiles MiniRocket and MultiRocket with numba on first use (about 40 and 55 s on two
cores, then cached in aeon's `__pycache__`). Their fitted states are persisted without torch
objects (see `torchfree`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from sklearn.ensemble import ExtraTreesClassifier  # type: ignore[import-untyped,unused-ignore]
from sklearn.linear_model import RidgeClassifierCV  # type: ignore[import-untyped,unused-ignore]
from sklearn.pipeline import Pipeline  # type: ignore[import-untyped,unused-ignore]
from sklearn.preprocessing import StandardScaler  # type: ignore[import-untyped,unused-ignore]

from terrainlog.models.base import SegmentClassifier
from terrainlog.models.declare import JOBS_DOC, SEED, STANDARDISE, Param, positive
from terrainlog.models.torchfree import torch_free, with_torch

__all__ = ["MiniRocketPipeline", "MultiRocketHydraPipeline", "QuantPipeline"]

MIN_SAMPLES = 9  # the convolution kernels of the rockets are 9 samples long


class _AeonPipeline(SegmentClassifier):
    """Common part: a torch-free persisted state."""

    def __getstate__(self) -> dict[str, Any]:
        state: dict[str, Any] = super().__getstate__()
        if "model_" in state:
            state = {**state, "model_": torch_free(state["model_"])}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "model_" in state:
            state = {**state, "model_": with_torch(state["model_"])}
        super().__setstate__(state)


class MiniRocketPipeline(_AeonPipeline):
    """minirocket: aeon's MiniRocket transform and a ridge classifier head."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_kernels": Param(int, "MiniRocket features (rounded down to a multiple of 84)", positive),
        "max_dilations_per_kernel": Param(int, "dilations per kernel at most", positive),
        "n_jobs": Param(int, JOBS_DOC),
        "standardise": STANDARDISE,
        "random_state": SEED,
    }
    _tags: ClassVar[dict[str, Any]] = {"min_samples": MIN_SAMPLES, "standardise": True}

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        n_kernels: int = 10_000,
        max_dilations_per_kernel: int = 32,
        n_jobs: int = 1,
        random_state: Any = 0,
        standardise: bool = True,
    ) -> None:
        self.channel_names = channel_names
        self.n_kernels = n_kernels
        self.max_dilations_per_kernel = max_dilations_per_kernel
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.standardise = standardise

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    def _make_model(self) -> Pipeline:
        from aeon.transformations.collection.convolution_based import (  # type: ignore[import-untyped,unused-ignore]
            MiniRocket,
        )

        rocket = MiniRocket(
            n_kernels=self.n_kernels,
            max_dilations_per_kernel=self.max_dilations_per_kernel,
            n_jobs=self.n_jobs,
            random_state=self.random_state,
        )
        return Pipeline(
            [
                ("minirocket", rocket),
                ("scale", StandardScaler(with_mean=False)),
                ("ridge", RidgeClassifierCV(alphas=np.logspace(-3, 3, 10))),
            ]
        )


class MultiRocketHydraPipeline(_AeonPipeline):
    """multirocket-hydra: aeon's MultiRocketHydraClassifier (ridge head)."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_kernels": Param(int, "Hydra kernels per group", positive),
        "n_groups": Param(int, "Hydra kernel groups", positive),
        "n_jobs": Param(int, JOBS_DOC),
        "standardise": STANDARDISE,
        "random_state": SEED,
    }
    # MultiRocket convolves the first differences too
    _tags: ClassVar[dict[str, Any]] = {"min_samples": MIN_SAMPLES + 1, "standardise": True}

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        n_kernels: int = 8,
        n_groups: int = 64,
        n_jobs: int = 1,
        random_state: Any = 0,
        standardise: bool = True,
    ) -> None:
        self.channel_names = channel_names
        self.n_kernels = n_kernels
        self.n_groups = n_groups
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.standardise = standardise

    def _make_model(self) -> Any:
        from aeon.classification.convolution_based import (  # type: ignore[import-untyped,unused-ignore]
            MultiRocketHydraClassifier,
        )

        return MultiRocketHydraClassifier(
            n_kernels=self.n_kernels,
            n_groups=self.n_groups,
            n_jobs=self.n_jobs,
            random_state=self.random_state,
        )

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    def _decision(self, model: Any, data: Any) -> Any:
        """The ridge head's decision function on the Hydra and MultiRocket features, made as
        aeon's `MultiRocketHydraClassifier._predict` makes them for `predict`."""
        hydra = model._scale_hydra.transform(model._transform_hydra.transform(data))
        multirocket = model._scale_multirocket.transform(
            model._transform_multirocket.transform(data)
        )
        return model.classifier.decision_function(np.concatenate((hydra, multirocket), axis=1))


class QuantPipeline(_AeonPipeline):
    """quant: aeon's QUANTClassifier (quantiles over dyadic intervals) with the extra trees
    head aeon uses by default (max_features 0.1, entropy), `n_estimators` of them."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "interval_depth": Param(
            int, "depth of the dyadic intervals (2^depth - 1 of them)", positive
        ),
        "quantile_divisor": Param(
            int, "an interval of m samples gives m / this quantiles", positive
        ),
        "n_estimators": Param(int, "extra trees of the head", positive),
        "n_jobs": Param(int, "processes for the trees"),
        "random_state": SEED,
    }
    _tags: ClassVar[dict[str, Any]] = {"min_samples": MIN_SAMPLES}

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        interval_depth: int = 6,
        quantile_divisor: int = 4,
        n_estimators: int = 200,
        n_jobs: int = 1,
        random_state: Any = 0,
    ) -> None:
        self.channel_names = channel_names
        self.interval_depth = interval_depth
        self.quantile_divisor = quantile_divisor
        self.n_estimators = n_estimators
        self.n_jobs = n_jobs
        self.random_state = random_state

    def _methods(self) -> frozenset[str]:
        return frozenset({"predict_proba"})

    def _make_model(self) -> Any:
        from aeon.classification.interval_based import (  # type: ignore[import-untyped,unused-ignore]
            QUANTClassifier,
        )

        trees = ExtraTreesClassifier(
            n_estimators=self.n_estimators,
            max_features=0.1,
            criterion="entropy",
            n_jobs=self.n_jobs,
            random_state=self.random_state,
        )
        return QUANTClassifier(
            interval_depth=self.interval_depth,
            quantile_divisor=self.quantile_divisor,
            estimator=trees,
            random_state=self.random_state,
        )
