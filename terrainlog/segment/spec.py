"""Segmentation specs: which kind of segment, with which parameters, from which channels.

A profile lists the segmentations ingest runs by default (`segments:`); `terrainlog segment`
adds others later. Specs are plain frozen dataclasses so that they hash, compare and
serialise to the canonical JSON that goes into segment ids.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any, Literal

from terrainlog.errors import TerrainlogError

__all__ = [
    "KINDS",
    "ContactSpec",
    "PatchSpec",
    "SegmentSpec",
    "SpecError",
    "WindowSpec",
    "parse_params",
    "parse_spec",
]


class SpecError(TerrainlogError, ValueError):
    """A segmentation spec is malformed: `field` names the key, the message what was expected."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


@dataclass(frozen=True)
class WindowSpec:
    """Fixed-length time windows (Puppy II, BorealTC)."""

    length_s: float = 2.56
    stride_s: float = 1.28
    kind: Literal["window"] = "window"


@dataclass(frozen=True)
class PatchSpec:
    """A patch every `length_m` of travelled distance (SherpaTT).

    `speed` names the linear-speed fields whose mean drives the distance, or `angular` fields
    (rad/s) times `wheel_radius_m`; `source: gnss` integrates the DGPS track instead.
    """

    length_m: float = 0.3
    source: Literal["wheels", "gnss"] = "wheels"
    speed_fields: tuple[str, ...] = ()
    angular_fields: tuple[str, ...] = ()
    wheel_radius_m: float = 0.0
    kind: Literal["patch"] = "patch"


@dataclass(frozen=True)
class ContactSpec:
    """Stance phases per leg, by the accelerometer sign rule or a force threshold."""

    rule: Literal["accel_sign", "force_threshold"] = "force_threshold"
    channel: str = "wrench"
    field: str = "force.z"  # per member "<leg>.force.z"; a glob ("normal_*") sums its matches
    window: int = 5  # accel_sign: sliding-window length in samples
    savgol_window: int = 11
    savgol_order: int = 3
    high: float = 20.0  # force_threshold: on above high, off below low
    low: float = 5.0
    kind: Literal["contact"] = "contact"


SegmentSpec = WindowSpec | PatchSpec | ContactSpec
KINDS: dict[str, type[SegmentSpec]] = {
    "window": WindowSpec,
    "patch": PatchSpec,
    "contact": ContactSpec,
}


@lru_cache(maxsize=1024)
def canonical_json(spec: SegmentSpec) -> str:
    """The spec as sorted, compact JSON: equal specs give equal strings."""
    return json.dumps(asdict(spec), sort_keys=True, separators=(",", ":"))


def parse_params(pairs: dict[str, str], where: str = "--param") -> dict[str, Any]:
    """KEY=VALUE texts (`--param length_m=0.5`) to values, each VALUE read as YAML within
    terrainlog's budget (no alias bombs, bounded nesting); SpecError names a bad one."""
    from terrainlog.safe_yaml import YamlError, load_yaml

    out: dict[str, Any] = {}
    for key, text in pairs.items():
        try:
            out[key] = load_yaml(text)
        except YamlError as exc:
            shown = text if len(text) <= 40 else text[:37] + "..."
            raise SpecError(f"{where} {key}", f"cannot read the value {shown!r}: {exc}") from None
    return out


def parse_spec(raw: Any, where: str = "segments") -> SegmentSpec:
    """A spec from a mapping such as {kind: patch, length_m: 0.3}; SpecError names the key."""
    if not isinstance(raw, dict):
        raise SpecError(where, f"expected a mapping, got {type(raw).__name__}")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise SpecError(f"{where}.kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    cls = KINDS[kind]
    known = {f.name: f for f in fields(cls)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "kind":
            continue
        if key not in known:
            raise SpecError(
                f"{where}.{key}",
                f"unknown key for kind {kind}; expected one of: "
                f"{', '.join(k for k in known if k != 'kind')}",
            )
        default = getattr(cls(), key)
        values[key] = _coerce(value, default, f"{where}.{key}")
    spec = cls(**values)
    _check(spec, where)
    return spec


def _coerce(value: Any, default: Any, where: str) -> Any:
    if isinstance(default, tuple):
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SpecError(where, f"expected a list of field names, got {value!r}")
        return tuple(value)
    if isinstance(default, bool | str):
        if not isinstance(value, type(default)):
            raise SpecError(where, f"expected a {type(default).__name__}, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(where, f"expected a whole number, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(where, f"expected a number, got {value!r}")
    return float(value)


def _check(spec: SegmentSpec, where: str) -> None:
    if isinstance(spec, WindowSpec):
        if spec.length_s <= 0:
            raise SpecError(f"{where}.length_s", f"must be positive, got {spec.length_s}")
        if spec.stride_s <= 0:
            raise SpecError(f"{where}.stride_s", f"must be positive, got {spec.stride_s}")
    elif isinstance(spec, PatchSpec):
        if spec.length_m <= 0:
            raise SpecError(f"{where}.length_m", f"must be positive, got {spec.length_m}")
        if spec.source not in ("wheels", "gnss"):
            raise SpecError(f"{where}.source", f"expected wheels or gnss, got {spec.source!r}")
        if spec.source == "wheels" and not (spec.speed_fields or spec.angular_fields):
            raise SpecError(where, "a wheel patch needs speed_fields or angular_fields")
        if spec.angular_fields and spec.wheel_radius_m <= 0:
            raise SpecError(f"{where}.wheel_radius_m", "angular_fields need a positive radius")
    else:
        if spec.rule not in ("accel_sign", "force_threshold"):
            raise SpecError(
                f"{where}.rule", f"expected accel_sign or force_threshold, got {spec.rule!r}"
            )
        if spec.window < 1:
            raise SpecError(f"{where}.window", f"must be at least 1, got {spec.window}")
        if spec.rule == "force_threshold" and spec.high <= spec.low:
            raise SpecError(f"{where}.high", f"must exceed low ({spec.low}), got {spec.high}")
