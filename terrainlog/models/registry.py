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
import json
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
    "CONFIDENCE_TEXT",
    "CONTRASTIVE_VARIANTS",
    "PIPELINES",
    "RATE_PARAM",
    "AlofConfig",
    "ChannelRequirement",
    "ContrastiveConfig",
    "MiniRocketConfig",
    "MultiRocketHydraConfig",
    "ParamError",
    "ParamInfo",
    "PipelineInfo",
    "PipelineSpec",
    "QuantConfig",
    "ResNetConfig",
    "RocketFusionConfig",
    "SailRCNNAllConfig",
    "SailRCNNConfig",
    "SailRCNNControlConfig",
    "SailRConfig",
    "SherpaTTConfig",
    "SpectralCNNConfig",
    "config_fields",
    "describe_pipeline",
    "describe_pipelines",
    "make_config",
    "make_pipeline",
    "pipeline_names",
    "pipeline_params",
    "pipelines_json",
    "pipelines_text",
    "required_channels",
]


class ParamError(TerrainlogError, ValueError):
    """A pipeline parameter is unknown or has a bad value; names the pipeline and the key."""


def _positive(config: Any, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if value is not None and not value > 0:
            raise ParamError(f"{name} must be positive, got {value!r}")


def param(default: Any, doc: str) -> Any:
    """A config field with its one-line doc (shown by `terrainlog pipelines`)."""
    return dataclasses.field(default=default, metadata={"doc": doc})


_SEED_DOC = "seed of every random choice (train's --seed when not given)"
_JOBS_DOC = "worker threads or processes for the transform"
_RATE_DOC = "sampling rate of X in Hz (default: the dataset version's rate)"


@dataclass(frozen=True)
class SherpaTTConfig:
    """sherpatt-svm: SherpaTT features, validity-index forward selection, linear SVM."""

    validity: str = param("wb", "validity index ranking the features: wb, pc, intersection, union")
    f1_gain: float = param(0.005, "a feature must raise the mean macro-F1 by more than this")
    n_repeats: int = param(3, "SVM fits (internal splits) per candidate feature")
    start_f1: float = param(0.0, "macro-F1 the selection walk starts from (the seed: 0.6)")
    C: float = param(1.0, "SVM penalty")
    wheel_radius_m: float | None = param(None, "wheel radius R in m; sinkage features need it")
    drive_joint: str = param("", "suffix naming wheel w's drive joint: joints/<w><drive_joint>")
    min_load_n: float = param(1.0, "normal load |F_Z| in N under which friction is undefined")
    min_slip: float = param(0.01, "slip |s| under which stiffness ratios are undefined")
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        if self.validity not in VALIDITY:
            raise ParamError(
                f"validity must be one of {', '.join(VALIDITY)}, got {self.validity!r}"
            )
        _positive(self, "n_repeats", "C", "wheel_radius_m")


@dataclass(frozen=True)
class AlofConfig:
    """alof-adaboost: ALoF's haptic features, one-vs-all AdaBoost on decision stumps."""

    rate_hz: float = param(100.0, _RATE_DOC)
    min_frequency_hz: float = param(5.0, "the dominant frequency is searched above this, Hz")
    n_estimators: int = param(50, "boosted stumps per class")
    learning_rate: float = param(1.0, "AdaBoost's shrinkage of each stump")
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "n_estimators", "learning_rate")


@dataclass(frozen=True)
class SailRConfig:
    """sailr-svm-puk: SAIL-R's per-step features, [0, 1] scaling, SVM with the PUK kernel."""

    rate_hz: float = param(100.0, _RATE_DOC + "; of the resampled steps where resampled")
    drive_joint: str = param("", "suffix naming foot f's motor: joints/<f><drive_joint>")
    omega: float = param(1.0, "PUK kernel's tailing factor")
    sigma: float = param(1.0, "PUK kernel's width")
    C: float = param(1.0, "SVM penalty")
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "omega", "sigma", "C")


@dataclass(frozen=True)
class MiniRocketConfig:
    """minirocket: aeon's MiniRocket transform with a ridge classifier head."""

    n_kernels: int = param(10_000, "MiniRocket features (rounded down to a multiple of 84)")
    max_dilations_per_kernel: int = param(32, "dilations per kernel at most")
    n_jobs: int = param(1, _JOBS_DOC)
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        _positive(self, "n_kernels", "max_dilations_per_kernel")


@dataclass(frozen=True)
class MultiRocketHydraConfig:
    """multirocket-hydra: aeon's MultiRocket and Hydra features with a ridge head."""

    n_kernels: int = param(8, "Hydra kernels per group")
    n_groups: int = param(64, "Hydra kernel groups")
    n_jobs: int = param(1, _JOBS_DOC)
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        _positive(self, "n_kernels", "n_groups")


@dataclass(frozen=True)
class QuantConfig:
    """quant: aeon's QUANT (interval quantiles, extra trees)."""

    interval_depth: int = param(6, "depth of the dyadic intervals (2^depth - 1 of them)")
    quantile_divisor: int = param(4, "an interval of m samples gives m / this quantiles")
    n_estimators: int = param(200, "extra trees of the head")
    n_jobs: int = param(1, "processes for the trees")
    random_state: int = param(0, _SEED_DOC)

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

    rate_hz: float = param(100.0, _RATE_DOC)
    n_kernels: int = param(10_000, "MiniRocket features of each rocket block")
    blocks: str = param(
        "auto", "auto (inner folds choose) or rocket joined by + with diff, haptic, moments"
    )
    inner_folds: int = param(3, "inner folds of the training runs that choose blocks and penalty")
    n_jobs: int = param(1, _JOBS_DOC)
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        _positive(self, "rate_hz", "n_kernels")
        problem = blocks_problem(self.blocks)
        if problem:
            raise ParamError(problem)
        if self.inner_folds < 2:
            raise ParamError(f"inner_folds must be at least 2, got {self.inner_folds}")


_DEVICE_DOC = "torch device: auto (CUDA when present, else CPU), cpu or cuda"
_FEATURE_VARIANTS = ("raw", "all", "control")


@dataclass(frozen=True)
class _NetworkConfig:
    """The parameters every torch pipeline shares: learning rate, batch, device and seed."""

    lr: float = param(1e-3, "AdamW's learning rate")
    batch_size: int = param(64, "segments per mini-batch")
    device: str = param("auto", _DEVICE_DOC)
    random_state: int = param(0, _SEED_DOC)

    def __post_init__(self) -> None:
        if self.device not in {"auto", "cpu", "cuda"}:
            raise ParamError(f"device must be auto, cpu or cuda, got {self.device!r}")
        _positive(self, "lr", "batch_size")


@dataclass(frozen=True)
class _EarlyStoppingConfig(_NetworkConfig):
    """The supervised torch pipelines' training: dropout and early stopping on an inner
    split of whole runs."""

    dropout: float = param(0.5, "dropout on the learned features")
    max_epochs: int = param(60, "epochs at most")
    patience: int = param(10, "epochs without a lower validation loss before stopping")
    val_fraction: float = param(0.2, "share of the segments (whole runs) for early stopping")

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "max_epochs", "patience", "val_fraction")
        if not 0 <= self.dropout < 1 or not self.val_fraction < 1:
            raise ParamError("dropout must be in [0, 1) and val_fraction in (0, 1)")


@dataclass(frozen=True)
class SailRCNNConfig(_EarlyStoppingConfig):
    """sailr-cnn: SAIL-R's 1D CNN (torch) on steps resampled to 69 samples; terrain and
    taxonomy-class heads; early stopping on an inner split grouped by run."""

    features: str = param("raw", "hand features before the first FC layer: raw, all, control")
    class_head: str = param(
        "builtin", "higher-level class head: builtin (taxonomy), none, or terrain=class,..."
    )
    length: int = param(69, "samples each step is resampled to")
    width: int = param(24, "channels of the four conv layers")
    hidden: int = param(64, "units of the first fully connected layer")
    lr: float = param(1e-4, "Adam's learning rate")
    batch_size: int = param(32, "segments per mini-batch")
    max_epochs: int = param(200, "epochs at most")
    patience: int = param(20, "epochs without a lower validation loss before stopping")
    rate_hz: float = param(100.0, _RATE_DOC + "; for the hand features")
    drive_joint: str = param("", "suffix naming foot f's motor: joints/<f><drive_joint>")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.features not in _FEATURE_VARIANTS:
            raise ParamError(
                f"features must be one of {', '.join(_FEATURE_VARIANTS)}, got {self.features!r}"
            )
        _positive(self, "length", "width", "hidden", "rate_hz")
        if self.length < 16:
            raise ParamError(f"length must be at least 16 (four max-pools), got {self.length}")


@dataclass(frozen=True)
class SailRCNNAllConfig(SailRCNNConfig):
    """sailr-cnn-all: sailr-cnn with all of SAIL-R's hand features joined before the FC
    layers (the seed's best variant)."""

    features: str = param("all", "hand features before the first FC layer: raw, all, control")


@dataclass(frozen=True)
class SailRCNNControlConfig(SailRCNNConfig):
    """sailr-cnn-control: sailr-cnn with the control-input features (motor RPM and current)
    joined before the FC layers."""

    features: str = param("control", "hand features before the first FC layer: raw, all, control")


@dataclass(frozen=True)
class ResNetConfig(_EarlyStoppingConfig):
    """resnet1d: a small 1D ResNet ensemble (torch) with augmentation; early stopping on
    an inner split grouped by run."""

    width: int = param(32, "channels of the first block (then twice that)")
    dropout: float = param(0.2, "dropout before the head")
    weight_decay: float = param(1e-4, "AdamW's weight decay")
    n_models: int = param(1, "networks (own seed and inner split) whose softmax is averaged")
    downsample: int = param(1, "average each window over blocks of this many samples first")
    shift: float = param(0.1, "random circular time shift, up to this share of a window")
    scale: float = param(0.1, "random amplitude factor within 1 +- this")
    jitter: float = param(0.05, "Gaussian jitter in standard deviations of a channel")

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "width", "n_models", "downsample")
        if not 0 <= self.shift < 1 or self.scale < 0 or self.jitter < 0 or self.weight_decay < 0:
            raise ParamError("shift must be in [0, 1); scale, jitter, weight_decay not negative")


@dataclass(frozen=True)
class SpectralCNNConfig(_EarlyStoppingConfig):
    """spectral-cnn: an ensemble of small conv nets (torch) over the windows' log spectra,
    with channel means and spreads; augmentation; early stopping on inner run splits."""

    bin_pool: int = param(1, "spectrum bins averaged into one")
    width: int = param(24, "channels of the four conv layers")
    hidden: int = param(64, "units of the first fully connected layer")
    weight_decay: float = param(1e-4, "AdamW's weight decay")
    n_models: int = param(5, "networks (own seed and inner split) whose softmax is averaged")
    gain: float = param(0.2, "random gain per channel on the log spectra, within +- this")
    jitter: float = param(0.1, "Gaussian jitter on the standardised log spectra")

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "bin_pool", "width", "hidden", "n_models")
        if self.weight_decay < 0 or self.gain < 0 or self.jitter < 0:
            raise ParamError("weight_decay, gain and jitter must not be negative")


@dataclass(frozen=True)
class RocketSpectralConfig(_EarlyStoppingConfig):
    """rocket-spectral: MiniRocket + ridge and one spectral-cnn network (torch), fitted on
    the inner training runs and fused by a weight chosen on held-out runs."""

    n_kernels: int = param(10_000, "MiniRocket features")
    max_dilations_per_kernel: int = param(32, "MiniRocket's dilations per kernel at most")
    bin_pool: int = param(2, "spectrum bins averaged into one")
    width: int = param(24, "channels of the four conv layers")
    hidden: int = param(64, "units of the first fully connected layer")
    weight_decay: float = param(1e-4, "AdamW's weight decay")
    val_fraction: float = param(0.2, "share of the segments (whole runs) held out for the fusion")
    refit: bool = param(True, "fit both parts again on every training run after the fusion")
    gain: float = param(0.2, "random gain per channel on the log spectra, within +- this")
    jitter: float = param(0.1, "Gaussian jitter on the standardised log spectra")

    def __post_init__(self) -> None:
        super().__post_init__()
        _positive(self, "n_kernels", "max_dilations_per_kernel", "bin_pool", "width", "hidden")
        if self.weight_decay < 0 or self.gain < 0 or self.jitter < 0:
            raise ParamError("weight_decay, gain and jitter must not be negative")


_ENCODERS = ("ts2vec-ssim", "ts2vec", "lstm-ae", "rocket")
_REDUCERS = ("nca", "pca", "lda")
_ENCODER_DOC = "ts2vec-ssim (the seed), ts2vec (no SSIM term), lstm-ae or rocket"
_REDUCER_DOC = "reduction before the GMM and KNN: nca (the seed), pca or lda"


@dataclass(frozen=True)
class ContrastiveConfig(_NetworkConfig):
    """contrastive-attributes: seed 000's extractor (torch): a TS2Vec-style encoder trained
    without labels (hierarchical contrastive + SSIM loss), NCA, a GMM of terrain
    attributes, KNN."""

    encoder: str = param("ts2vec-ssim", _ENCODER_DOC)
    reducer: str = param("nca", _REDUCER_DOC)
    length: int = param(69, "samples each segment is resampled to")
    hidden: int = param(64, "channels of the dilated blocks")
    output_dims: int = param(320, "representation size (rocket: twice its kernels)")
    depth: int = param(10, "dilated residual blocks (dilation 2^i)")
    n_iters: int = param(200, "encoder training iterations")
    batch_size: int = param(8, "segments per encoder iteration")
    lr: float = param(1e-3, "AdamW's learning rate of the encoder")
    ssim_weight: float = param(1.0, "weight of the SSIM term (ts2vec-ssim)")
    n_dims: int = param(2, "dimensions of the reduced space (the attributes)")
    n_components: int = param(0, "GMM components (0: one per terrain)")
    n_init: int = param(5, "GMM initialisations (at least 5)")
    n_neighbors: int = param(5, "neighbours of the KNN classifier")
    max_fit_samples: int = param(2000, "segments NCA, PCA or LDA is fitted on at most")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.encoder not in _ENCODERS:
            raise ParamError(f"encoder must be one of {', '.join(_ENCODERS)}, got {self.encoder!r}")
        if self.reducer not in _REDUCERS:
            raise ParamError(f"reducer must be one of {', '.join(_REDUCERS)}, got {self.reducer!r}")
        _positive(self, "length", "hidden", "output_dims", "depth", "n_iters")
        _positive(self, "n_dims", "n_neighbors", "max_fit_samples")
        if self.n_init < 5:
            raise ParamError(f"n_init must be at least 5, got {self.n_init}")
        if self.n_components < 0 or self.ssim_weight < 0:
            raise ParamError("n_components and ssim_weight must not be negative")


@dataclass(frozen=True)
class ContrastiveTS2VecConfig(ContrastiveConfig):
    """contrastive-ts2vec: contrastive-attributes with the plain TS2Vec loss (no SSIM term),
    the seed's ablation."""

    encoder: str = param("ts2vec", _ENCODER_DOC)


@dataclass(frozen=True)
class ContrastiveLSTMConfig(ContrastiveConfig):
    """contrastive-lstm-ae: contrastive-attributes with an LSTM autoencoder as the encoder,
    the seed's ablation."""

    encoder: str = param("lstm-ae", _ENCODER_DOC)


@dataclass(frozen=True)
class ContrastiveRocketConfig(ContrastiveConfig):
    """contrastive-rocket: contrastive-attributes with ROCKET's random kernels (160 kernels,
    320 features) as the encoder, the seed's ablation."""

    encoder: str = param("rocket", _ENCODER_DOC)


@dataclass(frozen=True)
class ContrastivePCAConfig(ContrastiveConfig):
    """contrastive-pca: contrastive-attributes with PCA instead of NCA, the seed's ablation."""

    reducer: str = param("pca", _REDUCER_DOC)


@dataclass(frozen=True)
class ContrastiveLDAConfig(ContrastiveConfig):
    """contrastive-lda: contrastive-attributes with LDA instead of NCA, the seed's ablation."""

    reducer: str = param("lda", _REDUCER_DOC)


CONTRASTIVE_VARIANTS: dict[str, type] = {
    "contrastive-attributes": ContrastiveConfig,
    "contrastive-ts2vec": ContrastiveTS2VecConfig,
    "contrastive-lstm-ae": ContrastiveLSTMConfig,
    "contrastive-rocket": ContrastiveRocketConfig,
    "contrastive-pca": ContrastivePCAConfig,
    "contrastive-lda": ContrastiveLDAConfig,
}


def _lazy(module: str, name: str) -> Callable[[Any, tuple[str, ...]], SegmentClassifier]:
    """A factory importing its (torch) pipeline's module only when called."""

    def build(config: Any, channel_names: tuple[str, ...]) -> SegmentClassifier:
        import importlib

        cls: type[SegmentClassifier] = getattr(importlib.import_module(module), name)
        return cls(channel_names=channel_names, **dataclasses.asdict(config))

    return build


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
    "sailr-cnn": PipelineSpec(
        SailRCNNConfig,
        _lazy("terrainlog.models.sailr_cnn", "SailRCNNClassifier"),
        _ANY,
        SailRCNNConfig.__doc__ or "",
    ),
    "sailr-cnn-all": PipelineSpec(
        SailRCNNAllConfig,
        _lazy("terrainlog.models.sailr_cnn", "SailRCNNClassifier"),
        ChannelRequirement(STEP_SOURCES, "shear and joint velocity and current add features"),
        SailRCNNAllConfig.__doc__ or "",
    ),
    "sailr-cnn-control": PipelineSpec(
        SailRCNNControlConfig,
        _lazy("terrainlog.models.sailr_cnn", "SailRCNNClassifier"),
        ChannelRequirement(STEP_SOURCES, "and the feet's joint velocity or current"),
        SailRCNNControlConfig.__doc__ or "",
    ),
    "resnet1d": PipelineSpec(
        ResNetConfig,
        _lazy("terrainlog.models.resnet", "ResNetClassifier"),
        _ANY,
        ResNetConfig.__doc__ or "",
    ),
}
PIPELINES["spectral-cnn"] = PipelineSpec(
    SpectralCNNConfig,
    _lazy("terrainlog.models.spectral", "SpectralCNNClassifier"),
    _ANY,
    SpectralCNNConfig.__doc__ or "",
)
PIPELINES["rocket-spectral"] = PipelineSpec(
    RocketSpectralConfig,
    _lazy("terrainlog.models.hybrid", "RocketSpectralClassifier"),
    _ANY,
    RocketSpectralConfig.__doc__ or "",
)
for _name, _config in CONTRASTIVE_VARIANTS.items():
    PIPELINES[_name] = PipelineSpec(
        _config,
        _lazy("terrainlog.models.contrastive", "ContrastiveAttributesClassifier"),
        _ANY,
        _config.__doc__ or "",
    )


# The per-step Puppy II family registers itself in `puppy_registry`, which builds its specs
# from the names above (so it is imported here, after them).
from terrainlog.models.puppy_registry import PUPPY_PIPELINES  # noqa: E402

PIPELINES.update(PUPPY_PIPELINES)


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


def config_fields(config: type) -> list[dataclasses.Field[Any]]:
    """A config's fields in the order help texts show them: the pipeline's own parameters
    first, then those of its bases (shared through `_NetworkConfig` or the puppy configs'
    base), so the shared training parameters and the seed come last; a field stays with
    the class that introduced it, wherever a subclass gives it another default."""
    mro = config.__mro__

    def introduced_by(name: str) -> int:
        return max(i for i, cls in enumerate(mro) if name in vars(cls).get("__annotations__", {}))

    fields = dataclasses.fields(config)
    return sorted(fields, key=lambda f: introduced_by(f.name))  # stable: declaration order


def pipeline_params(name: str) -> dict[str, tuple[str, Any]]:
    """{parameter: (type, default)} of pipeline `name`, for help texts."""
    config = _spec(name).config
    hints = _hints(config)
    return {f.name: (_type_name(hints[f.name]), f.default) for f in config_fields(config)}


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


RATE_PARAM = "rate_hz"  # the parameter a dataset version's sample rate fills


@dataclass(frozen=True)
class ParamInfo:
    """One parameter of a pipeline, read from its config dataclass."""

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
    """Pipeline `name`'s description, channel needs and parameters (from its config)."""
    spec = _spec(name)
    hints = _hints(spec.config)
    params = tuple(
        ParamInfo(f.name, _type_name(hints[f.name]), f.default, str(f.metadata.get("doc", "")))
        for f in config_fields(spec.config)
    )
    return PipelineInfo(
        name=name,
        description=_description(name, spec.summary),
        channels=spec.requirement.describe(),
        channel_patterns=spec.requirement.any_of,
        params=params,
        confidence=CONFIDENCE_TEXT[spec.factory(spec.config(), ()).confidence_method()],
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
