"""The registry of training pipelines: name -> (config dataclass, factory, channel needs).

    from terrainlog.models.registry import make_pipeline, pipeline_names, required_channels
    model = make_pipeline("sherpatt-svm", channel_names, validity="pc", f1_gain="0.01")
    model.fit(X, y, groups=runs)

Every config is a frozen dataclass whose fields are the pipeline's parameters (all but
`channel_names`); `make_config` builds one from keyword values, coercing strings (as
`--param k=v` gives them) to the field's type, and names unknown keys and bad values.
`required_channels(name)` says which channel fields a pipeline needs; `make_pipeline` checks
them against `channel_names` before anything is fitted.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

from terrainlog.errors import TerrainlogError
from terrainlog.features.channels import MissingChannelsError, check_channel_names
from terrainlog.features.sherpatt import SHERPATT_SOURCES
from terrainlog.features.steps import STEP_SOURCES
from terrainlog.models.alof import AlofClassifier
from terrainlog.models.base import SegmentClassifier
from terrainlog.models.fusion import RocketFusionClassifier, blocks_problem
from terrainlog.models.rocket import MiniRocketPipeline, MultiRocketHydraPipeline, QuantPipeline
from terrainlog.models.sailr import SailRClassifier
from terrainlog.models.sherpatt import VALIDITY, SherpaTTClassifier

__all__ = [
    "PIPELINES",
    "AlofConfig",
    "ChannelRequirement",
    "MiniRocketConfig",
    "MultiRocketHydraConfig",
    "ParamError",
    "PipelineSpec",
    "QuantConfig",
    "RocketFusionConfig",
    "SailRConfig",
    "SherpaTTConfig",
    "make_config",
    "make_pipeline",
    "pipeline_names",
    "pipeline_params",
    "required_channels",
]


class ParamError(TerrainlogError, ValueError):
    """A pipeline parameter is unknown or has a bad value; names the pipeline and the key."""


def _positive(config: Any, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if value is not None and not value > 0:
            raise ParamError(f"{name} must be positive, got {value!r}")


@dataclass(frozen=True)
class SherpaTTConfig:
    """sherpatt-svm: SherpaTT features, validity-index forward selection, linear SVM."""

    validity: str = "wb"  # wb | pc | intersection | union
    f1_gain: float = 0.005  # a feature must raise the mean macro F1 by more than this
    n_repeats: int = 3  # SVM fits (internal splits) per candidate
    start_f1: float = 0.0  # F1 the walk starts from (the seed: 0.6, two classes)
    C: float = 1.0
    wheel_radius_m: float | None = None  # R of equations 5, 6, 10; sinkage needs it
    drive_joint: str = ""  # joint of instance w is joints/<w><drive_joint>
    min_load_n: float = 1.0  # |F_Z| under this: friction ratios undefined
    min_slip: float = 0.01  # |s| under this: stiffness ratios undefined
    random_state: int = 0

    def __post_init__(self) -> None:
        if self.validity not in VALIDITY:
            raise ParamError(
                f"validity must be one of {', '.join(VALIDITY)}, got {self.validity!r}"
            )
        _positive(self, "n_repeats", "C", "wheel_radius_m")


@dataclass(frozen=True)
class AlofConfig:
    """alof-adaboost: ALoF's haptic features, one-vs-all AdaBoost on decision stumps."""

    rate_hz: float = 100.0  # sampling rate of X
    min_frequency_hz: float = 5.0  # dominant frequency is searched above this
    n_estimators: int = 50
    learning_rate: float = 1.0
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "n_estimators", "learning_rate")


@dataclass(frozen=True)
class SailRConfig:
    """sailr-svm-puk: SAIL-R's per-step features, [0, 1] scaling, SVM with the PUK kernel."""

    rate_hz: float = 100.0  # sampling rate of X (of the resampled steps)
    drive_joint: str = ""  # the motor of foot f is joints/<f><drive_joint>
    omega: float = 1.0  # PUK tailing factor
    sigma: float = 1.0  # PUK width
    C: float = 1.0
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "omega", "sigma", "C")


@dataclass(frozen=True)
class MiniRocketConfig:
    """minirocket: aeon's MiniRocket transform with a ridge classifier head."""

    n_kernels: int = 10_000
    max_dilations_per_kernel: int = 32
    n_jobs: int = 1
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "n_kernels", "max_dilations_per_kernel")


@dataclass(frozen=True)
class MultiRocketHydraConfig:
    """multirocket-hydra: aeon's MultiRocket and Hydra features with a ridge head."""

    n_kernels: int = 8  # Hydra kernels per group
    n_groups: int = 64
    n_jobs: int = 1
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "n_kernels", "n_groups")


@dataclass(frozen=True)
class QuantConfig:
    """quant: aeon's QUANT (interval quantiles, extra trees)."""

    interval_depth: int = 6
    quantile_divisor: int = 4
    n_estimators: int = 200  # extra trees of the head
    n_jobs: int = 1  # processes for the trees
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "interval_depth", "quantile_divisor", "n_estimators")


def _pattern(field_pattern: str) -> re.Pattern[str]:
    regex = re.escape(field_pattern)
    regex = regex.replace(re.escape("{name}"), r"[A-Za-z0-9_\-]+")
    return re.compile(regex.replace(re.escape("{i}"), "[0-9]+"))


@dataclass(frozen=True)
class ChannelRequirement:
    """What a pipeline needs of X's rows: at least one field matching one of `any_of`
    ("channel/field" patterns with {name} and {i} as in schemas/channels.yaml), or any rows
    at all when `any_of` is empty."""

    any_of: tuple[str, ...] = ()
    note: str = ""

    def satisfied_by(self, channel_names: Iterable[str]) -> bool:
        names = list(channel_names)
        if not self.any_of:
            return bool(names)
        patterns = [_pattern(p) for p in self.any_of]
        return any(p.fullmatch(n) for p in patterns for n in names)

    def check(self, who: str, channel_names: Iterable[str]) -> None:
        names = check_channel_names(channel_names)
        if not self.satisfied_by(names):
            raise MissingChannelsError(who, [f"one of {', '.join(self.any_of)}"], names)

    def describe(self) -> str:
        if not self.any_of:
            return "any channel rows"
        text = "at least one of " + ", ".join(self.any_of)
        return f"{text} ({self.note})" if self.note else text


class PipelineSpec(NamedTuple):
    """A registered pipeline: its config dataclass, factory and channel needs."""

    config: type
    factory: Callable[[Any, tuple[str, ...]], SegmentClassifier]
    requirement: ChannelRequirement
    summary: str


@dataclass(frozen=True)
class RocketFusionConfig:
    """rocket-fusion: MiniRocket of segments and differences, haptic and moment features;
    blocks and ridge penalty tuned on inner folds of the training runs."""

    rate_hz: float = 100.0  # sampling rate of X
    n_kernels: int = 10_000
    blocks: str = "auto"  # auto (inner folds choose) or e.g. rocket+diff+haptic
    inner_folds: int = 3
    n_jobs: int = 1
    random_state: int = 0

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "n_kernels")
        problem = blocks_problem(self.blocks)
        if problem:
            raise ParamError(problem)
        if self.inner_folds < 2:
            raise ParamError(f"inner_folds must be at least 2, got {self.inner_folds}")


def _factory(cls: type[SegmentClassifier]) -> Callable[[Any, tuple[str, ...]], SegmentClassifier]:
    def build(config: Any, channel_names: tuple[str, ...]) -> SegmentClassifier:
        return cls(channel_names=channel_names, **dataclasses.asdict(config))

    return build


_ANY = ChannelRequirement()

PIPELINES: dict[str, PipelineSpec] = {
    "sherpatt-svm": PipelineSpec(
        SherpaTTConfig,
        _factory(SherpaTTClassifier),
        ChannelRequirement(SHERPATT_SOURCES, "more fields give more features"),
        SherpaTTConfig.__doc__ or "",
    ),
    "alof-adaboost": PipelineSpec(
        AlofConfig, _factory(AlofClassifier), _ANY, AlofConfig.__doc__ or ""
    ),
    "sailr-svm-puk": PipelineSpec(
        SailRConfig,
        _factory(SailRClassifier),
        ChannelRequirement(STEP_SOURCES, "shear and joint velocity and current add features"),
        SailRConfig.__doc__ or "",
    ),
    "minirocket": PipelineSpec(
        MiniRocketConfig, _factory(MiniRocketPipeline), _ANY, MiniRocketConfig.__doc__ or ""
    ),
    "multirocket-hydra": PipelineSpec(
        MultiRocketHydraConfig,
        _factory(MultiRocketHydraPipeline),
        _ANY,
        MultiRocketHydraConfig.__doc__ or "",
    ),
    "quant": PipelineSpec(QuantConfig, _factory(QuantPipeline), _ANY, QuantConfig.__doc__ or ""),
    "rocket-fusion": PipelineSpec(
        RocketFusionConfig,
        _factory(RocketFusionClassifier),
        _ANY,
        RocketFusionConfig.__doc__ or "",
    ),
}


def pipeline_names() -> list[str]:
    """The registered pipelines, in registry order."""
    return list(PIPELINES)


def _spec(name: str) -> PipelineSpec:
    spec = PIPELINES.get(name)
    if spec is None:
        raise ParamError(f"unknown pipeline {name!r}; known: {', '.join(PIPELINES)}")
    return spec


def required_channels(name: str) -> ChannelRequirement:
    """Which channel fields pipeline `name` needs (check one with `.check(name, names)`)."""
    return _spec(name).requirement


@cache
def _hints(config: type) -> dict[str, Any]:
    return typing.get_type_hints(config)


def pipeline_params(name: str) -> dict[str, tuple[str, Any]]:
    """{parameter: (type, default)} of pipeline `name`, for help texts."""
    config = _spec(name).config
    hints = _hints(config)
    return {f.name: (_type_name(hints[f.name]), f.default) for f in dataclasses.fields(config)}


def _type_name(hint: Any) -> str:
    if isinstance(hint, type):
        return hint.__name__
    return " | ".join("None" if a is type(None) else a.__name__ for a in typing.get_args(hint))


_TRUE, _FALSE = {"true", "yes", "1", "on"}, {"false", "no", "0", "off"}


def _parse(text: str, kind: type) -> Any:
    if kind is bool:
        lowered = text.strip().lower()
        if lowered in _TRUE | _FALSE:
            return lowered in _TRUE
        raise ValueError("expected true or false")
    if kind is str:
        return text
    return kind(text.strip())


def _coerce(key: str, value: Any, hint: Any) -> Any:
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    nullable = type(None) in options
    kinds = [k for k in options if k is not type(None)]
    if value is None or (
        isinstance(value, str) and nullable and value.strip().lower() in {"none", "null", ""}
    ):
        if nullable:
            return None
        raise ParamError(f"{key} cannot be none")
    for kind in kinds:
        if isinstance(value, str):
            try:
                return _parse(value, kind)
            except ValueError:
                continue
        if isinstance(value, kind) and not (kind is not bool and isinstance(value, bool)):
            return value
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
    raise ParamError(f"{key} must be {_type_name(hint)}, got {value!r}")


def make_config(name: str, params: Mapping[str, Any] | None = None) -> Any:
    """The config of pipeline `name` from keyword values (strings are coerced)."""
    config = _spec(name).config
    fields = {f.name for f in dataclasses.fields(config)}
    given = dict(params or {})
    unknown = sorted(set(given) - fields)
    if unknown:
        raise ParamError(
            f"{name}: unknown parameter {unknown[0]!r}; known: {', '.join(sorted(fields))}"
        )
    hints = _hints(config)
    try:
        values = {k: _coerce(k, v, hints[k]) for k, v in given.items()}
        return config(**values)
    except ParamError as error:
        raise ParamError(f"{name}: {error}") from None


def make_pipeline(name: str, channel_names: Iterable[str], **params: Any) -> SegmentClassifier:
    """An unfitted pipeline `name` for X with rows `channel_names`, after checking that the
    rows hold what it needs (`MissingChannelsError`) and its parameters (`ParamError`)."""
    spec = _spec(name)
    names = check_channel_names(channel_names)
    spec.requirement.check(name, names)
    return spec.factory(make_config(name, params), names)
