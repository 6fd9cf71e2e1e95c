"""The retrain config (`retrain.yaml`): the dataset recipe, the candidates, the promotion
rule, what to do after a promotion, where reports go, and the hooks.

    name: terrain                 # the model's name (and the dataset's, unless dataset.name)
    dataset:                      # the options of `dataset create`
      segments: window
      filters: ["purity>=0.9"]
      labels: latest
      split: run                  # folds left out: 5, or one per group when there are fewer
      channels: [imu, wheels]
    candidates:
      - pipeline: minirocket
        params: {n_kernels: 840}
      - pipeline: alof-adaboost
        calibrate: isotonic       # confidences calibrated on inner folds (`train --calibrate`)
    promotion:
      metric: macro_f1            # or accuracy
      margin: 0.01                # a challenger must beat the champion by more than this
      refresh: true               # a kept champion's refit on the new version becomes current
    predict: true                 # after a change of model, label the segments (model:<run>)
    reports: retrain-reports      # relative to this file; default <store>/reports/retrain
    hooks:
      on_promotion: "notify.sh promoted"
      on_failure: "notify.sh failed"

Without `dataset.folds` the folds are fitted as `dataset create` fits them when --folds is
left out: 5, or one per group when there are fewer (the retrain says so). `config_sha256`
hashes what decides the outcome (name, dataset, candidates, promotion, allow_untestable): a
change there is work for the next retrain even when no table moved.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from terrainlog.datasets.folds import DEFAULT_FOLDS
from terrainlog.datasets.model import DatasetSpec
from terrainlog.errors import TerrainlogError
from terrainlog.safe_yaml import YamlError, load_yaml

__all__ = [
    "METRICS",
    "Candidate",
    "ConfigError",
    "Hooks",
    "Promotion",
    "RetrainConfig",
    "load_config",
    "parse_config",
    "parse_interval",
]

METRICS = ("macro_f1", "accuracy")
_CANDIDATE_KEYS = {"pipeline", "params", "seed", "calibrate", "select_channels", "select_folds"}
_TOP_KEYS = {
    "name",
    "dataset",
    "candidates",
    "promotion",
    "predict",
    "reports",
    "hooks",
    "allow_untestable",
}
_DATASET_KEYS = {
    "name",
    "segments",
    "filters",
    "labels",
    "split",
    "folds",
    "seed",
    "channels",
    "length",
    "dtype",
}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")
_INTERVAL = re.compile(r"\s*(\d+(?:\.\d+)?)\s*(ms|s|m|h|d)?\s*\Z")
_UNIT_SECONDS = {"ms": 0.001, "s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}


class ConfigError(TerrainlogError):
    """A retrain config that cannot be used; names the file and the key at fault."""


@dataclass(frozen=True)
class Candidate:
    """One pipeline to train on every new version, with its parameters (as strings, the
    form `train --param` takes) and its seed."""

    pipeline: str
    params: tuple[tuple[str, str], ...] = ()
    seed: int = 0
    calibrate: str = "none"  # `train --calibrate`: none, temperature or isotonic
    select_channels: str = "none"  # `train --select-channels`: none, forward or backward
    select_folds: int = 3  # `train --select-folds`: inner folds of the selection

    @property
    def param_dict(self) -> dict[str, str]:
        return dict(self.params)

    def describe(self) -> str:
        given = ", ".join(f"{k}={v}" for k, v in self.params)
        name = f"{self.pipeline}({given})" if given else self.pipeline
        if self.calibrate != "none":
            name += f", calibrated ({self.calibrate})"
        if self.select_channels != "none":
            name += f", channels selected ({self.select_channels}, {self.select_folds} folds)"
        return name

    def decisive(self) -> dict[str, Any]:
        """What of this candidate decides a retrain's outcome (a candidate without
        calibration or selection hashes as it did before those options existed)."""
        out = asdict(self)
        if self.calibrate == "none":
            del out["calibrate"]
        if self.select_channels == "none":
            del out["select_channels"], out["select_folds"]
        return out


@dataclass(frozen=True)
class Promotion:
    metric: str = "macro_f1"
    margin: float = 0.0
    refresh: bool = True


@dataclass(frozen=True)
class Hooks:
    on_promotion: str | None = None
    on_failure: str | None = None


@dataclass(frozen=True)
class RetrainConfig:
    name: str
    dataset_name: str
    spec: DatasetSpec
    candidates: tuple[Candidate, ...]
    promotion: Promotion = field(default_factory=Promotion)
    predict: bool = True
    reports: Path | None = None  # None: <store>/reports/retrain
    hooks: Hooks = field(default_factory=Hooks)
    allow_untestable: bool = False
    source: str = "<config>"
    fit_folds: bool = False  # no dataset.folds: 5, or one fold per group when there are fewer

    def sha256(self) -> str:
        """The hash of what decides a retrain's outcome (not reports, hooks or predict)."""
        decisive = {
            "name": self.name,
            "dataset_name": self.dataset_name,
            "spec": asdict(self.spec),
            "candidates": [c.decisive() for c in self.candidates],
            "promotion": asdict(self.promotion),
            "allow_untestable": self.allow_untestable,
        }
        if self.fit_folds:  # only then: the hash of a config that gives its folds stays put
            decisive["fit_folds"] = True
        text = json.dumps(decisive, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()

    def report_root(self, store_root: Path) -> Path:
        """Where reports go: the config's `reports`, else reports/retrain in the store's
        local folder (for an S3 store, its folder of the local cache: `Store.local_root`)."""
        return self.reports if self.reports is not None else store_root / "reports" / "retrain"


def load_config(path: Path) -> RetrainConfig:
    """Read and check `path`; every problem is a `ConfigError` naming the file."""
    path = Path(path)
    try:
        raw = load_yaml(path.read_text())  # within a budget: no alias bombs, no duplicate keys
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the retrain config ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except YamlError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from exc
    return parse_config(raw, source=str(path), base=path.parent)


def parse_config(raw: Any, *, source: str = "<config>", base: Path | None = None) -> RetrainConfig:
    """A config from its parsed YAML; relative report paths are taken from `base`."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping with name, dataset and candidates")
    _no_unknown(source, "", raw, _TOP_KEYS)
    name = _name(source, "name", raw.get("name"))
    dataset = _mapping(source, "dataset", raw.get("dataset"))
    _no_unknown(source, "dataset.", dataset, _DATASET_KEYS)
    reports = raw.get("reports")
    if reports is not None and not isinstance(reports, str):
        raise ConfigError(f"{source}: reports: expected a folder path")
    report_path = None
    if reports is not None:
        report_path = Path(reports) if Path(reports).is_absolute() else (base or Path()) / reports
    return RetrainConfig(
        name=name,
        dataset_name=_name(source, "dataset.name", dataset.get("name", name)),
        spec=_spec(source, dataset),
        candidates=_candidates(source, raw.get("candidates")),
        promotion=_promotion(source, raw.get("promotion") or {}),
        predict=_bool(source, "predict", raw.get("predict", True)),
        reports=report_path,
        hooks=_hooks(source, raw.get("hooks") or {}),
        allow_untestable=_bool(source, "allow_untestable", raw.get("allow_untestable", False)),
        source=source,
        fit_folds="folds" not in dataset,
    )


def _no_unknown(source: str, prefix: str, raw: dict[str, Any], known: set[str]) -> None:
    unknown = sorted(set(map(str, raw)) - known)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key {prefix}{unknown[0]}; expected one of "
            f"{', '.join(prefix + k for k in sorted(known))}"
        )


def _mapping(source: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {key}: expected a mapping")
    return value


def _name(source: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigError(
            f"{source}: {key}: expected a name of letters, digits, '.', '_' or '-', got {value!r}"
        )
    return value


def _bool(source: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{source}: {key}: expected true or false, got {value!r}")
    return value


def _int(source: str, key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{source}: {key}: expected a whole number, got {value!r}")
    return value


def _strings(source: str, key: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        return tuple(v.strip() for v in value.split(",") if v.strip())
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{source}: {key}: expected a list of strings")
    return tuple(value)


def _spec(source: str, dataset: dict[str, Any]) -> DatasetSpec:
    kind = dataset.get("segments")
    if kind not in ("window", "patch", "contact"):
        raise ConfigError(f"{source}: dataset.segments: expected window, patch or contact")
    filters = dataset.get("filters", [])
    length = dataset.get("length")
    return DatasetSpec(
        kind=kind,
        filters=(filters,) if isinstance(filters, str) else _strings(source, "filters", filters),
        label_rule=str(dataset.get("labels", "latest")),
        split_by=str(dataset.get("split", "run")),
        folds=_int(source, "dataset.folds", dataset.get("folds", DEFAULT_FOLDS)),
        seed=_int(source, "dataset.seed", dataset.get("seed", 0)),
        channels=_strings(source, "dataset.channels", dataset.get("channels", [])),
        length=None if length is None else _int(source, "dataset.length", length),
        dtype=str(dataset.get("dtype", "float32")),
    )


def _candidates(source: str, raw: Any) -> tuple[Candidate, ...]:
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{source}: candidates: expected a list of pipelines")
    out = []
    for number, entry in enumerate(raw, 1):
        item = {"pipeline": entry} if isinstance(entry, str) else entry
        where = f"candidates[{number}]"
        if not isinstance(item, dict) or not isinstance(item.get("pipeline"), str):
            raise ConfigError(f"{source}: {where}: expected a pipeline name or a mapping with one")
        _no_unknown(source, f"{where}.", item, _CANDIDATE_KEYS)
        params = _mapping(source, f"{where}.params", item.get("params") or {})
        select = _selection(source, f"{where}.select_channels", item.get("select_channels"))
        folds = _int(source, f"{where}.select_folds", item.get("select_folds", 3))
        if folds < 2:
            raise ConfigError(f"{source}: {where}.select_folds: expected at least 2, got {folds}")
        out.append(
            Candidate(
                pipeline=item["pipeline"],
                params=tuple(sorted((str(k), _param_text(v)) for k, v in params.items())),
                seed=_int(source, f"{where}.seed", item.get("seed", 0)),
                calibrate=_calibrate(source, f"{where}.calibrate", item.get("calibrate", "none")),
                select_channels=select,
                select_folds=folds,
            )
        )
    _check_pipelines(source, out)
    if len(set(out)) < len(out):
        raise ConfigError(f"{source}: candidates: the same pipeline and parameters twice")
    return tuple(out)


def _selection(source: str, key: str, value: Any) -> str:
    from terrainlog.models.channel_select import METHODS

    value = "none" if value is None else value
    if value not in METHODS:
        raise ConfigError(f"{source}: {key}: expected one of {', '.join(METHODS)}, got {value!r}")
    return str(value)


def _calibrate(source: str, key: str, value: Any) -> str:
    from terrainlog.models.calibration import METHODS

    if value not in METHODS:
        raise ConfigError(f"{source}: {key}: expected one of {', '.join(METHODS)}, got {value!r}")
    return str(value)


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return "none" if value is None else str(value)


def _check_pipelines(source: str, candidates: list[Candidate]) -> None:
    from terrainlog.models.registry import pipeline_params

    for number, candidate in enumerate(candidates, 1):
        try:
            known = pipeline_params(candidate.pipeline)
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"{source}: candidates[{number}]: {exc}") from exc
        for key, _value in candidate.params:
            if key not in known:
                raise ConfigError(
                    f"{source}: candidates[{number}]: {candidate.pipeline} has no parameter "
                    f"{key!r}; it has: {', '.join(sorted(known))}"
                )


def _promotion(source: str, raw: Any) -> Promotion:
    raw = _mapping(source, "promotion", raw)
    _no_unknown(source, "promotion.", raw, {"metric", "margin", "refresh"})
    metric = raw.get("metric", "macro_f1")
    if metric not in METRICS:
        raise ConfigError(f"{source}: promotion.metric: expected one of {', '.join(METRICS)}")
    margin = raw.get("margin", 0.0)
    if isinstance(margin, bool) or not isinstance(margin, int | float) or margin < 0:
        raise ConfigError(f"{source}: promotion.margin: expected a number >= 0, got {margin!r}")
    refresh = _bool(source, "promotion.refresh", raw.get("refresh", True))
    return Promotion(metric=metric, margin=float(margin), refresh=refresh)


def _hooks(source: str, raw: Any) -> Hooks:
    raw = _mapping(source, "hooks", raw)
    _no_unknown(source, "hooks.", raw, {"on_promotion", "on_failure"})
    for key, value in raw.items():
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{source}: hooks.{key}: expected a shell command")
    return Hooks(on_promotion=raw.get("on_promotion"), on_failure=raw.get("on_failure"))


def parse_interval(text: str) -> float:
    """`90`, `30s`, `15m`, `1h`, `1d`, `250ms` as seconds (> 0)."""
    match = _INTERVAL.match(text)
    seconds = float(match.group(1)) * _UNIT_SECONDS[match.group(2) or "s"] if match else 0.0
    if seconds <= 0:
        raise ConfigError(f"--every {text!r}: expected a positive interval such as 30s, 15m, 1h")
    return seconds
