"""The registry of training pipelines: name -> estimator class, defaults, channel needs.

    from terrainlog.models.registry import make_pipeline, pipeline_names, required_channels
    model = make_pipeline("sherpatt-svm", channel_names, validity="pc", f1_gain="0.01")
    model.fit(X, y, groups=runs)

A pipeline is declared once, on its estimator class (`terrainlog.models.declare`): its
parameters in `_parameter_constraints` (type, one-line doc, checks; the default is the
`__init__` default), its capabilities in `_tags`. This module registers the pipelines
(`declare.register`: the class, defaults that differ from its own for a variant, channel
needs, the types a saved model holds), and `puppy_registry` registers the Puppy II ones into
the same `PIPELINES`. Everything else is read from the declarations: `make_config` coerces
strings (as `--param k=v` gives them) to the declared types and names unknown keys and bad
values; `describe_pipelines` gives `terrainlog pipelines` its text; `trusted_types` the
types `persist` loads; `network_estimator` the classes a network file may name.
`required_channels(name)` says which channel fields a pipeline needs; `make_pipeline` checks
them against `channel_names` before anything is fitted.
"""

from __future__ import annotations

import dataclasses
import json
import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from terrainlog.features.channels import check_channel_names
from terrainlog.features.sherpatt import SHERPATT_SOURCES
from terrainlog.features.steps import STEP_SOURCES
from terrainlog.models import puppy_registry
from terrainlog.models.alof import AlofClassifier
from terrainlog.models.base import SegmentClassifier
from terrainlog.models.declare import (
    GENERIC_PARAMS,
    PIPELINES,
    ChannelRequirement,
    Param,
    ParamError,
    Registration,
    get_tags,
    parameter_specs,
    register,
)
from terrainlog.models.fusion import RocketFusionClassifier
from terrainlog.models.rocket import MiniRocketPipeline, MultiRocketHydraPipeline, QuantPipeline
from terrainlog.models.sailr import SailRClassifier
from terrainlog.models.sherpatt import SherpaTTClassifier

__all__ = [
    "CONFIDENCE_TEXT",
    "CONTRASTIVE_VARIANTS",
    "PIPELINES",
    "RATE_PARAM",
    "ChannelRequirement",
    "ParamError",
    "ParamInfo",
    "PipelineInfo",
    "Registration",
    "describe_pipeline",
    "describe_pipelines",
    "make_config",
    "make_pipeline",
    "network_estimator",
    "network_name",
    "pipeline_names",
    "pipeline_params",
    "pipeline_tags",
    "pipelines_json",
    "pipelines_text",
    "required_channels",
    "trusted_types",
]

_ANY = ChannelRequirement()
_STEPS = ChannelRequirement(STEP_SOURCES, "shear and joint velocity and current add features")
_TORCH_PARTS = (
    "terrainlog.models.torchfree.ModuleState",
    "terrainlog.models.torchfree.TensorArray",
)

register(
    "sherpatt-svm",
    SherpaTTClassifier,
    summary="SherpaTT features, validity-index forward selection, linear SVM",
    requirement=ChannelRequirement(SHERPATT_SOURCES, "more fields give more features"),
    parts=(
        "terrainlog.features.sherpatt.SherpaTTFeatures",
        "terrainlog.models.sherpatt.ForwardSelectionSVC",
    ),
)
register(
    "alof-adaboost",
    AlofClassifier,
    summary="ALoF's haptic features, one-vs-all AdaBoost on decision stumps",
    parts=("terrainlog.features.haptic.HapticFeatures",),
)
register(
    "sailr-svm-puk",
    SailRClassifier,
    summary="SAIL-R's per-step features, [0, 1] scaling, SVM with the PUK kernel",
    requirement=_STEPS,
    parts=("terrainlog.features.steps.StepFeatures", "terrainlog.models.sailr.PUKSVC"),
)
register(
    "minirocket",
    MiniRocketPipeline,
    summary="aeon's MiniRocket transform with a ridge classifier head",
)
register(
    "multirocket-hydra",
    MultiRocketHydraPipeline,
    summary="aeon's MultiRocket and Hydra features with a ridge head",
    parts=_TORCH_PARTS,
)
register(
    "quant",
    QuantPipeline,
    summary="aeon's QUANT (interval quantiles, extra trees)",
    parts=_TORCH_PARTS,
)
register(
    "rocket-fusion",
    RocketFusionClassifier,
    summary="MiniRocket of segments and differences, haptic and moment features; blocks "
    "and ridge penalty tuned on inner folds of the training runs",
    parts=("terrainlog.models.fusion.FusionModel",),
)
_SAILR_CNN = "terrainlog.models.sailr_cnn.SailRCNNClassifier"
register(
    "sailr-cnn",
    _SAILR_CNN,
    summary="SAIL-R's 1D CNN (torch) on steps resampled to 69 samples; terrain and "
    "taxonomy-class heads; early stopping on an inner split grouped by run",
)
register(
    "sailr-cnn-all",
    _SAILR_CNN,
    defaults={"features": "all"},
    requirement=_STEPS,
    summary="sailr-cnn with all of SAIL-R's hand features joined before the FC layers (the "
    "seed's best variant)",
)
register(
    "sailr-cnn-control",
    _SAILR_CNN,
    defaults={"features": "control"},
    requirement=ChannelRequirement(STEP_SOURCES, "and the feet's joint velocity or current"),
    summary="sailr-cnn with the control-input features (motor RPM and current) joined "
    "before the FC layers",
)
register(
    "resnet1d",
    "terrainlog.models.resnet.ResNetClassifier",
    summary="a small 1D ResNet ensemble (torch) with augmentation; early stopping on an "
    "inner split grouped by run",
)
register(
    "spectral-cnn",
    "terrainlog.models.spectral.SpectralCNNClassifier",
    summary="an ensemble of small conv nets (torch) over the windows' log spectra, with "
    "channel means and spreads; augmentation; early stopping on inner run splits",
)
register(
    "rocket-spectral",
    "terrainlog.models.hybrid.RocketSpectralClassifier",
    summary="MiniRocket + ridge and one spectral-cnn network (torch), fitted on the inner "
    "training runs and fused by a weight chosen on held-out runs",
)

CONTRASTIVE_VARIANTS: dict[str, tuple[dict[str, str], str]] = {
    "contrastive-attributes": (
        {},
        "seed 000's extractor (torch): a TS2Vec-style encoder trained without labels "
        "(hierarchical contrastive + SSIM loss), NCA, a GMM of terrain attributes, KNN",
    ),
    "contrastive-ts2vec": (
        {"encoder": "ts2vec"},
        "contrastive-attributes with the plain TS2Vec loss (no SSIM term), the seed's ablation",
    ),
    "contrastive-lstm-ae": (
        {"encoder": "lstm-ae"},
        "contrastive-attributes with an LSTM autoencoder as the encoder, the seed's ablation",
    ),
    "contrastive-rocket": (
        {"encoder": "rocket"},
        "contrastive-attributes with ROCKET's random kernels (160 kernels, 320 features) as "
        "the encoder, the seed's ablation",
    ),
    "contrastive-pca": (
        {"reducer": "pca"},
        "contrastive-attributes with PCA instead of NCA, the seed's ablation",
    ),
    "contrastive-lda": (
        {"reducer": "lda"},
        "contrastive-attributes with LDA instead of NCA, the seed's ablation",
    ),
}
"""The contrastive variants: {name: (defaults differing from contrastive-attributes', summary)}."""
for _name, (_defaults, _summary) in CONTRASTIVE_VARIANTS.items():
    register(
        _name,
        "terrainlog.models.contrastive.ContrastiveAttributesClassifier",
        defaults=_defaults,
        summary=_summary,
    )

puppy_registry.register_puppy()


def pipeline_names() -> list[str]:
    """The registered pipelines, in registry order."""
    return list(PIPELINES)


def _spec(name: str) -> Registration:
    spec = PIPELINES.get(name)
    if spec is None:
        raise ParamError(f"unknown pipeline {name!r}; known: {', '.join(PIPELINES)}")
    return spec


def required_channels(name: str) -> ChannelRequirement:
    """Which channel fields pipeline `name` needs (check one with `.check(name, names)`)."""
    return _spec(name).requirement


def _declared(name: str) -> tuple[dict[str, Param], dict[str, Any]]:
    """Pipeline `name`'s declared parameters (help order) and their defaults, the generic
    parameters every pipeline takes (`declare.GENERIC_PARAMS`) last."""
    spec = _spec(name)
    params = {**parameter_specs(spec.estimator_class())}
    defaults = spec.defaults_of()
    for key, (param, default) in GENERIC_PARAMS.items():
        params[key] = param
        defaults.setdefault(key, default)
    return params, defaults


def pipeline_params(name: str) -> dict[str, tuple[str, Any]]:
    """{parameter: (type, default)} of pipeline `name`, for help texts."""
    params, defaults = _declared(name)
    return {k: (_type_name(p.type), defaults[k]) for k, p in params.items()}


def pipeline_tags(name: str) -> dict[str, Any]:
    """The capability tags of pipeline `name`'s estimator (`declare.get_tags`)."""
    return get_tags(_spec(name).estimator_class())


def _type_name(hint: Any) -> str:
    if isinstance(hint, type):
        return hint.__name__
    return " | ".join("None" if a is type(None) else a.__name__ for a in typing_args(hint))


def typing_args(hint: Any) -> tuple[Any, ...]:
    return tuple(hint.__args__) if isinstance(hint, types.UnionType) else (hint,)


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
    options = typing_args(hint)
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


def make_config(name: str, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every parameter of pipeline `name` (its defaults, then `params`: strings coerced to
    the declared types), checked; a `ParamError` names an unknown key or a bad value."""
    declared, defaults = _declared(name)
    given = dict(params or {})
    unknown = sorted(set(given) - set(declared))
    if unknown:
        raise ParamError(
            f"{name}: unknown parameter {unknown[0]!r}; known: {', '.join(sorted(declared))}"
        )
    try:
        values = {k: _coerce(k, v, declared[k].type) for k, v in given.items()}
        merged = {**defaults, **values}
        for key, spec in declared.items():
            problem = spec.problem(key, merged[key])
            if problem:
                raise ParamError(problem)
    except ParamError as error:
        raise ParamError(f"{name}: {error}") from None
    return merged


def make_pipeline(name: str, channel_names: Iterable[str], **params: Any) -> SegmentClassifier:
    """An unfitted pipeline `name` for X with rows `channel_names`, after checking that the
    rows hold what it needs (`MissingChannelsError`) and its parameters (`ParamError`)."""
    spec = _spec(name)
    names = check_channel_names(channel_names)
    spec.requirement.check(name, names)
    built: SegmentClassifier = spec.build(names, make_config(name, params))
    return built


def trusted_types() -> tuple[str, ...]:
    """The terrainlog types a saved skops model may hold: each registered pipeline's class
    and the parts its registration names, learned (network-file) pipelines left out."""
    found: dict[str, None] = {}
    for spec in PIPELINES.values():
        if not get_tags(spec.estimator_class())["learned"]:
            found.update(dict.fromkeys((spec.class_path, *spec.parts)))
    return tuple(found)


def network_name(estimator: Any) -> str:
    """The name a network file records for a learned estimator: the pipeline registered with
    its class and none of its defaults changed (`sailr-cnn` for every sailr-cnn variant,
    which the file's parameters tell apart)."""
    path = f"{type(estimator).__module__}.{type(estimator).__qualname__}"
    for spec in PIPELINES.values():
        if spec.class_path == path and not spec.defaults:
            return spec.name
    raise ValueError(f"{type(estimator).__name__} is not a registered learned pipeline")


def network_estimator(name: str) -> type | None:
    """The learned estimator class a network file naming `name` is built as; None for a name
    that is not a registered learned pipeline (the file is then refused)."""
    spec = PIPELINES.get(name)
    if spec is None:
        return None
    cls = spec.estimator_class()
    return cls if get_tags(cls)["learned"] else None


RATE_PARAM = "rate_hz"  # the parameter a dataset version's sample rate fills


@dataclass(frozen=True)
class ParamInfo:
    """One parameter of a pipeline, read from its estimator's declaration."""

    name: str
    type: str
    default: Any
    doc: str

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PipelineInfo:
    """What `terrainlog pipelines` says of one registered pipeline."""

    name: str
    description: str
    channels: str  # in words
    channel_patterns: tuple[str, ...]  # "channel/field" patterns; empty: any rows
    params: tuple[ParamInfo, ...]
    confidence: str  # how predict's confidence is made (see models.base)

    def as_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "channels": self.channels,
            "channel_patterns": list(self.channel_patterns),
            "confidence": self.confidence,
            "params": [p.as_json() for p in self.params],
        }


CONFIDENCE_TEXT = {
    "probability": "the predicted class's probability",
    "softmax": "softmax of the decision function at the predicted class (a ranking score)",
}


def _description(name: str, summary: str) -> str:
    text = " ".join(summary.split())
    prefix = f"{name}: "
    return text[len(prefix) :] if text.startswith(prefix) else text


def describe_pipeline(name: str) -> PipelineInfo:
    """Pipeline `name`'s description, channel needs and parameters (from its declaration)."""
    spec = _spec(name)
    declared, defaults = _declared(name)
    params = tuple(
        ParamInfo(key, _type_name(p.type), defaults[key], p.doc) for key, p in declared.items()
    )
    return PipelineInfo(
        name=name,
        description=_description(name, spec.summary),
        channels=spec.requirement.describe(),
        channel_patterns=spec.requirement.any_of,
        params=params,
        confidence=CONFIDENCE_TEXT[spec.build((), {}).confidence_method()],
    )


def describe_pipelines() -> list[PipelineInfo]:
    """Every registered pipeline, in registry order."""
    return [describe_pipeline(name) for name in PIPELINES]


def _default_text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, str):
        return repr(value)
    return str(value)


def pipelines_text(infos: Iterable[PipelineInfo]) -> str:
    """The pipelines as `terrainlog pipelines` prints them: name, description, channels,
    then one line per parameter (`--param NAME=VALUE`)."""
    blocks = []
    for info in infos:
        lines = [info.name, f"  {info.description}", f"  channels: {info.channels}"]
        lines.append(f"  confidence: {info.confidence}")
        lines.append("  parameters (--param NAME=VALUE):")
        width = max(len(f"{p.name}: {p.type} = {_default_text(p.default)}") for p in info.params)
        for p in info.params:
            head = f"{p.name}: {p.type} = {_default_text(p.default)}"
            lines.append(f"    {head:{width}}  {p.doc}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def pipelines_json(infos: Iterable[PipelineInfo]) -> str:
    """The pipelines as JSON: a list of {name, description, channels, channel_patterns,
    confidence, params: [{name, type, default, doc}]}."""
    return json.dumps([info.as_json() for info in infos], indent=2)
