"""How a pipeline declares itself: its parameters and capabilities on the estimator class,
and its registration under a name.

Parameters (scikit-learn's `_parameter_constraints` style). Each estimator class lists its
parameters once, in `_parameter_constraints`, a dict of name -> `Param(type, doc, *checks)`;
the default is the estimator's `__init__` default (the signature is the one place defaults
live). A subclass adds its own entries and may re-declare a base's to change its doc or
checks. `parameter_specs(cls)` merges them along the MRO; `validate_params(estimator)`
checks the values (at fit, and when the registry builds a pipeline), raising `ParamError`.

    class AlofClassifier(SegmentClassifier):
        _parameter_constraints = {
            "rate_hz": Param(float, "sampling rate of X in Hz", positive),
            "n_estimators": Param(int, "boosted stumps per class", positive),
            "random_state": Param(int, "seed of every random choice"),
        }
        _tags = {"scale_invariant": True}

        def __init__(self, channel_names=(), *, rate_hz=100.0, n_estimators=50,
                     random_state=0): ...

Capabilities (aeon's `_tags` style). `_tags` on a class is a dict of capability -> value;
`get_tags(cls)` merges the dicts of the class and its bases (nearer classes win), so a
subclass states only what differs. The tags terrainlog reads are in `DEFAULT_TAGS`.

Registrations. `register(name, estimator, ...)` puts a pipeline into `PIPELINES` (one map,
which `registry` and `puppy_registry` both fill): the estimator class (or its dotted path,
imported only when needed, so that no torch is imported to list the pipelines), defaults
that differ from the class's own (a variant such as `sailr-cnn-all`), the channels it needs,
the types a saved model of it holds besides the estimator class (for persistence) and a
summary. This module imports no pipeline, so neither registry imports the other.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.features.channels import MissingChannelsError, check_channel_names

__all__ = [
    "DEFAULT_TAGS",
    "GENERIC_PARAMS",
    "JOBS_DOC",
    "PER_LOG",
    "PER_LOG_MODES",
    "PIPELINES",
    "RATE_DOC",
    "SEED",
    "SEED_DOC",
    "STANDARDISE",
    "ChannelRequirement",
    "Check",
    "Param",
    "ParamError",
    "Registration",
    "at_least",
    "below_one",
    "get_tags",
    "non_negative",
    "one_of",
    "parameter_specs",
    "positive",
    "register",
    "share",
    "validate_params",
]


class ParamError(TerrainlogError, ValueError):
    """A pipeline parameter is unknown or has a bad value; names the pipeline and the key."""


DEFAULT_TAGS: dict[str, Any] = {
    "per_step": False,  # jobs pass step labels and score steps (predict_steps)
    "min_samples": 1,  # shorter segments are padded with their last sample
    "learned": False,  # a torch pipeline, saved as safetensors + JSON
    "standardise": False,  # X's rows standardised on the training segments before the model
}


@dataclass(frozen=True)
class Check:
    """One constraint on a parameter's value: `test(value)` is true for a good value;
    `text` completes "NAME must be ..." for a bad one."""

    test: Callable[[Any], bool]
    text: str

    def problem(self, name: str, value: Any) -> str | None:
        try:
            good = value is None or bool(self.test(value))
        except (TypeError, ValueError):
            good = False
        return None if good else f"{name} must be {self.text}, got {value!r}"


positive = Check(lambda v: v > 0, "positive")
non_negative = Check(lambda v: v >= 0, "not negative")
below_one = Check(lambda v: v < 1, "below 1")
share = Check(lambda v: 0 < v <= 1, "in (0, 1]")


def at_least(low: float) -> Check:
    return Check(lambda v: v >= low, f"at least {low:g}")


def one_of(*options: str) -> Check:
    return Check(lambda v: v in options, f"one of {', '.join(options)}")


@dataclass(frozen=True)
class Param:
    """A declared parameter: the type `--param` values are read as (int, float, str, bool,
    or `float | None`), a one-line doc for the help, and the checks its value must pass."""

    type: Any
    doc: str
    checks: tuple[Check, ...] = ()

    def __init__(self, kind: Any, doc: str, *checks: Check) -> None:
        object.__setattr__(self, "type", kind)
        object.__setattr__(self, "doc", doc)
        object.__setattr__(self, "checks", checks)

    def problem(self, name: str, value: Any) -> str | None:
        for check in self.checks:
            found = check.problem(name, value)
            if found:
                return found
        return None


SEED_DOC = "seed of every random choice (train's --seed when not given)"
JOBS_DOC = "worker threads or processes for the transform"
RATE_DOC = "sampling rate of X in Hz (default: the dataset version's rate)"
SEED = Param(int, SEED_DOC)
STANDARDISE = Param(
    bool, "standardise each row with the training segments' mean and spread (kept with the model)"
)

# Generic parameters: options of every registered pipeline that act on X before the
# estimator sees it, so no estimator declares them; `--param` takes them like the others
# (name -> (Param, default)). `Registration.build` leaves them out of the estimator.
PER_LOG = "per_log"
PER_LOG_MODES = ("none", "centre", "standard")
GENERIC_PARAMS: dict[str, tuple[Param, Any]] = {
    PER_LOG: (
        Param(
            str,
            "centre (or standardise) each log's rows by that log's own statistics, in train "
            "and predict (models.per_log): none, centre or standard",
            one_of(*PER_LOG_MODES),
        ),
        "none",
    ),
}


def _declared(cls: type) -> dict[str, Param]:
    found: dict[str, Param] = vars(cls).get("_parameter_constraints", {})
    return found


def parameter_specs(cls: type) -> dict[str, Param]:
    """Every declared parameter of `cls`, in the order help texts show them: those the class
    itself introduces first, then those of its bases (so shared training parameters and the
    seed come last); each parameter's entry is the nearest class's."""
    mro = [c for c in cls.__mro__ if "_parameter_constraints" in vars(c)]
    introduced: dict[str, int] = {}
    for depth, owner in enumerate(mro):
        for name in _declared(owner):
            introduced[name] = depth  # the deepest (most basic) class that declares it
    order: list[str] = []
    for depth in range(len(mro) - 1, -1, -1):
        order[:0] = [n for n in _declared(mro[depth]) if introduced[n] == depth]
    specs: dict[str, Param] = {}
    for name in order:
        specs[name] = next(_declared(c)[name] for c in mro if name in _declared(c))
    return specs


def get_tags(cls: type) -> dict[str, Any]:
    """The capability tags of `cls`: `DEFAULT_TAGS`, then each class's `_tags` from the most
    basic to `cls` itself (nearer classes win)."""
    tags = dict(DEFAULT_TAGS)
    for owner in reversed(cls.__mro__):
        tags.update(vars(owner).get("_tags", {}))
    return tags


def init_params(cls: type) -> dict[str, Any]:
    """{parameter: default} of `cls.__init__`, `channel_names` (X's rows) left out."""
    signature = inspect.signature(cls)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if name not in {"self", "channel_names"} and p.kind is not p.VAR_KEYWORD
    }


def validate_params(estimator: Any) -> None:
    """A `ParamError` naming the first declared parameter whose value fails its checks."""
    for name, spec in parameter_specs(type(estimator)).items():
        problem = spec.problem(name, getattr(estimator, name))
        if problem:
            raise ParamError(problem)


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


@dataclass(frozen=True)
class Registration:
    """A registered pipeline: its estimator class (or the class's dotted path, imported on
    first use), the defaults that differ from the class's, its channel needs, the types a
    saved model holds besides the class (dotted paths, for persistence) and its summary."""

    name: str
    estimator: type | str
    defaults: Mapping[str, Any] = field(default_factory=dict)
    requirement: ChannelRequirement = ChannelRequirement()
    parts: tuple[str, ...] = ()
    summary: str = ""

    @property
    def class_path(self) -> str:
        """The estimator class's dotted path, without importing it."""
        if isinstance(self.estimator, str):
            return self.estimator
        return f"{self.estimator.__module__}.{self.estimator.__qualname__}"

    def estimator_class(self) -> type:
        if not isinstance(self.estimator, str):
            return self.estimator
        module, _, name = self.estimator.rpartition(".")
        cls: type = getattr(importlib.import_module(module), name)
        return cls

    def defaults_of(self) -> dict[str, Any]:
        """Every parameter's default for this pipeline: the class's, then the overrides."""
        return {**init_params(self.estimator_class()), **self.defaults}

    def build(self, channel_names: tuple[str, ...], params: Mapping[str, Any]) -> Any:
        """An unfitted estimator with these rows and parameters (defaults for the others);
        the generic parameters (`GENERIC_PARAMS`) are not the estimator's and are left out."""
        given = {k: v for k, v in {**self.defaults, **params}.items() if k not in GENERIC_PARAMS}
        return self.estimator_class()(channel_names=channel_names, **given)


PIPELINES: dict[str, Registration] = {}
"""Every registered pipeline by name, in registration order."""


def register(
    name: str,
    estimator: type | str,
    *,
    summary: str,
    defaults: Mapping[str, Any] | None = None,
    requirement: ChannelRequirement | None = None,
    parts: tuple[str, ...] = (),
) -> Registration:
    """Register pipeline `name` (a name registered twice is an error)."""
    if name in PIPELINES:
        raise ValueError(f"pipeline {name!r} is registered twice")
    entry = Registration(
        name, estimator, dict(defaults or {}), requirement or ChannelRequirement(), parts, summary
    )
    PIPELINES[name] = entry
    return entry
