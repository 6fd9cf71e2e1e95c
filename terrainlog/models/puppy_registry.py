"""The registrations of Puppy II's per-step pipelines (seed 004), merged into the registry.

`PUPPY_PIPELINES` maps `puppy-lr`, `puppy-elm`, `puppy-rc`, `puppy-rc-sfa` and `puppy-sfa2`
to their config dataclasses and factories, built with the registry's `PipelineSpec`,
`ChannelRequirement` and `param()`. This module imports the registry, so the registry imports
it only after defining those names, and merges the dict into `PIPELINES` there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from terrainlog.models.base import SegmentClassifier
from terrainlog.models.registry import ChannelRequirement, ParamError, PipelineSpec, param

__all__ = [
    "PUPPY_PIPELINES",
    "PuppyELMConfig",
    "PuppyLRConfig",
    "PuppyRCConfig",
    "PuppyRCSFAConfig",
    "PuppySFA2Config",
]

_SEED = "seed of the random weights, the ICA and the CMA-ES search (train's --seed)"
_LEAK = "leak rate a of the low-pass x(n) = (1 - a) x(n-1) + a f(n), in (0, 1]"
_PCA = "share of the (standardised) input rows PCA keeps, in (0, 1]"
_WASHOUT = "first steps of each sequence neither trained on nor deciding its segment"
_CMA = "CMA-ES generations tuning the parameters on inner folds (0: no tuning)"
_INNER = "inner folds of the training runs that score CMA-ES candidates"
_LOG = "folder of resumable CMA-ES search logs (empty: none)"
_JOBS = "processes evaluating a generation's candidates"
_NODES = "hidden nodes"
_RADIUS = "spectral radius the reservoir matrix is scaled to"
_SCALING = "factor on the input weights (drawn from {-1, 0, 1})"
_RIDGE = "ridge penalty of the readout (relative to the mean state energy)"
_SLOW = "slow features kept, and so terrain cells"
_BINS = "histogram bins per terrain cell"


def _check(config: Any) -> None:
    """The checks every puppy config shares."""
    if not 0 < config.leak_rate <= 1:
        raise ParamError(f"leak_rate must be in (0, 1], got {config.leak_rate!r}")
    if not 0 < config.pca_rate <= 1:
        raise ParamError(f"pca_rate must be in (0, 1], got {config.pca_rate!r}")
    if config.washout < 0 or config.cma_generations < 0:
        raise ParamError("washout and cma_generations must not be negative")
    if config.inner_folds < 2:
        raise ParamError(f"inner_folds must be at least 2, got {config.inner_folds}")
    if config.n_jobs < 1:
        raise ParamError(f"n_jobs must be at least 1, got {config.n_jobs}")
    for name in ("n_nodes", "input_scaling", "n_slow"):
        value = getattr(config, name, 1)
        if not value > 0:
            raise ParamError(f"{name} must be positive, got {value!r}")
    if getattr(config, "n_bins", 2) < 2:
        raise ParamError(f"n_bins must be at least 2, got {config.n_bins}")
    for name in ("ridge", "spectral_radius"):
        value = getattr(config, name, 0.0)
        if not value >= 0:
            raise ParamError(f"{name} must not be negative, got {value!r}")


@dataclass(frozen=True)
class _PuppyConfig:
    """The parameters every puppy pipeline shares: the inputs' low-pass and PCA, the
    washout, the CMA-ES search (generations, inner folds, log, processes) and the seed."""

    leak_rate: float = param(0.1, _LEAK)
    pca_rate: float = param(1.0, _PCA)
    washout: int = param(25, _WASHOUT)
    cma_generations: int = param(0, _CMA)
    inner_folds: int = param(3, _INNER)
    search_log: str = param("", _LOG)
    n_jobs: int = param(1, _JOBS)
    random_state: int = param(0, _SEED)

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True)
class PuppyLRConfig(_PuppyConfig):
    """puppy-lr: per-step terrain from the exponential low-pass of the inputs and a
    linear-regression readout (Puppy II, seed 004)."""

    ridge: float = param(1e-6, _RIDGE)


@dataclass(frozen=True)
class PuppyELMConfig(_PuppyConfig):
    """puppy-elm: per-step terrain from a leaky ELM (fixed weights in {-1, 0, 1}, tanh
    nodes) and a ridge readout (Puppy II, seed 004)."""

    n_nodes: int = param(100, _NODES)
    input_scaling: float = param(0.5, _SCALING)
    ridge: float = param(1e-6, _RIDGE)


@dataclass(frozen=True)
class PuppyRCConfig(_PuppyConfig):
    """puppy-rc: per-step terrain from a leaky echo state network (standard normal
    reservoir scaled to a spectral radius) and a ridge readout (Puppy II, seed 004)."""

    n_nodes: int = param(100, _NODES)
    spectral_radius: float = param(0.9, _RADIUS)
    input_scaling: float = param(0.5, _SCALING)
    ridge: float = param(1e-6, _RIDGE)


@dataclass(frozen=True)
class PuppyRCSFAConfig(_PuppyConfig):
    """puppy-rc-sfa: unsupervised terrain cells (leaky reservoir, slow feature analysis,
    FastICA) read out per step by histograms and Bayes' rule (Puppy II, seed 004)."""

    n_nodes: int = param(100, _NODES)
    spectral_radius: float = param(0.9, _RADIUS)
    input_scaling: float = param(0.5, _SCALING)
    n_slow: int = param(8, _SLOW)
    n_bins: int = param(10, _BINS)


@dataclass(frozen=True)
class PuppySFA2Config(_PuppyConfig):
    """puppy-sfa2: the SFA2 baseline: low-passed inputs expanded quadratically, slow
    feature analysis, FastICA terrain cells, histogram and Bayes readout (seed 004)."""

    n_slow: int = param(8, _SLOW)
    n_bins: int = param(10, _BINS)


def _factory(name: str) -> Callable[[Any, tuple[str, ...]], SegmentClassifier]:
    """A factory importing the classifiers only when a pipeline is built."""

    def build(config: Any, channel_names: tuple[str, ...]) -> SegmentClassifier:
        from terrainlog.models.puppy import classifiers

        cls: type[SegmentClassifier] = getattr(classifiers, name)
        return cls(channel_names=channel_names, **dataclasses.asdict(config))

    return build


_ANY = ChannelRequirement(note="per-step: sequences of a dataset with step targets")


def _spec(config: type, cls: str) -> PipelineSpec:
    return PipelineSpec(config, _factory(cls), _ANY, config.__doc__ or "")


PUPPY_PIPELINES: dict[str, PipelineSpec] = {
    "puppy-lr": _spec(PuppyLRConfig, "PuppyLRClassifier"),
    "puppy-elm": _spec(PuppyELMConfig, "PuppyELMClassifier"),
    "puppy-rc": _spec(PuppyRCConfig, "PuppyRCClassifier"),
    "puppy-rc-sfa": _spec(PuppyRCSFAConfig, "PuppyRCSFAClassifier"),
    "puppy-sfa2": _spec(PuppySFA2Config, "PuppySFA2Classifier"),
}
