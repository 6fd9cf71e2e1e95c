"""`terrainlog train`: fit a pipeline on a pinned dataset version, score it on the version's
run-wise folds, store the model and the out-of-fold predictions, and record the run.

On a dataset with step targets (`DatasetSpec(targets="step")`) every time step is scored too:
per-step pipelines (tagged `per_step`, such as the Puppy II ones) are fitted with the step
labels and predict every step; other pipelines predict whole segments, and each step takes
its segment's prediction. The share of labelled steps right (pooled and per fold) is
recorded beside the segment metrics (`metrics["steps"]`, `metrics["step_folds"]`), and the
predictions object holds each segment's `steps_true` and `steps_predicted` (-1: no label).

Pipelines that take a sample rate (`rate_hz`) get the dataset version's rate unless
`--param rate_hz=...` is given. A class a fold tests but its training part lacks (a class in
fewer groups than folds) is refused, or with `allow_untestable` left unscored in that fold:
the run's `split` text, its metrics JSON (`untestable`) and the predictions' `scored` column
say which segments were left out.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import resource
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

import terrainlog
from terrainlog.datasets.index import SEGMENT
from terrainlog.datasets.steps import PAD, own_steps
from terrainlog.engine import Engine, LocalEngine, using
from terrainlog.errors import TerrainlogError
from terrainlog.evaluation import Metrics, score
from terrainlog.models.declare import get_tags
from terrainlog.store import Store

__all__ = [
    "ENGINE_KEY",
    "FoldJob",
    "FoldResult",
    "RunResult",
    "TrainError",
    "Untestable",
    "check_trainable",
    "fit_fold",
    "predict_steps",
    "result_line",
    "run_calibrator",
    "run_cpu_seconds",
    "run_engine",
    "run_selection",
    "score_steps",
    "train",
    "untestable_parts",
]


# Where a run's record keeps the engine its folds ran on: a key of its metrics JSON.
ENGINE_KEY = "engine"
# ... and the CPU seconds of its folds' fits, beside the wall seconds of `fit_seconds`.
CPU_KEY = "fit_cpu_seconds"
# ... and, with --calibrate / --smooth, the calibrator and the smoother with their scores.
CALIBRATION_KEY = "calibration"
SMOOTHING_KEY = "smoothing"
# ... and, with --select-channels, the channel groups each fit chose on its inner folds.
SELECTION_KEY = "channel_selection"


def run_calibrator(row: dict[str, Any]) -> Any:
    """The final model's calibrator of a runs-table row (`Calibrator`), or None for a run
    trained without --calibrate."""
    from terrainlog.models.calibration import Calibrator

    value = json.loads(row["metrics"]).get(CALIBRATION_KEY)
    if not isinstance(value, dict) or not isinstance(value.get("final"), dict):
        return None
    return Calibrator.from_json(value["final"])


def run_engine(row: dict[str, Any]) -> dict[str, Any] | None:
    """The engine record of a runs-table row (`Engine.describe`); None for a run recorded
    before engines were."""
    value = json.loads(row["metrics"]).get(ENGINE_KEY)
    return value if isinstance(value, dict) else None


def run_cpu_seconds(row: dict[str, Any]) -> float | None:
    """The CPU seconds of a runs-table row's fold fits (see `fit_fold`); None for a run
    recorded before they were."""
    value = json.loads(row["metrics"]).get(CPU_KEY)
    return float(value) if isinstance(value, int | float) else None


class TrainError(TerrainlogError):
    """A training job that cannot run; raised before any fitting starts."""


@dataclass(frozen=True)
class Untestable:
    """A class a fold tests but its training part lacks: with `allow_untestable` its test
    segments in that fold are predicted but not scored."""

    fold: int
    label: str
    groups: tuple[str, ...]  # the class's groups in the fold's test part
    names: tuple[str, ...]  # how reports name them (log names for --split run)
    segments: int

    def describe(self) -> str:
        return (
            f"fold {self.fold}: class {self.label} ({self.segments} segments of "
            f"{', '.join(self.names)})"
        )

    def as_json(self) -> dict[str, Any]:
        return {
            "fold": self.fold,
            "label": self.label,
            "groups": list(self.groups),
            "names": list(self.names),
            "segments": self.segments,
        }


@dataclass
class RunResult:
    run_id: str
    dataset: str
    pipeline: str
    metrics: Metrics
    fold_metrics: list[Metrics]
    fit_seconds: float
    model_sha256: str
    untestable: list[Untestable] = field(default_factory=list)
    left_out_invalid: int = 0  # segments with invalid samples, neither trained nor scored
    step_metrics: Metrics | None = None  # per time step (datasets with step targets)
    step_fold_metrics: list[Metrics] = field(default_factory=list)
    engine: dict[str, Any] | None = None  # where the folds ran (`Engine.describe`)
    fit_cpu_seconds: float = 0.0  # CPU seconds of the folds' fits (fit_seconds: wall time)
    calibration: dict[str, Any] | None = None  # `--calibrate`: see evaluation/confidence.py
    smoothing: dict[str, Any] | None = None  # `--smooth`: see evaluation/confidence.py
    selection: dict[str, Any] | None = None  # `--select-channels`: see models/channel_select.py


def result_line(result: RunResult) -> str:
    """`train`'s one line: the pooled scores, which classes macro-F1 averages where it
    leaves some out, the fit's wall and CPU seconds, and what was left unscored."""
    line = (
        f"run {result.run_id}: {result.pipeline} on {result.dataset}: accuracy "
        f"{result.metrics.accuracy:.3f}, macro-F1 {result.metrics.macro_f1:.3f}"
        f"{result.metrics.macro_scope()} (out-of-fold), fit {result.fit_seconds:.1f} s "
        f"(CPU {result.fit_cpu_seconds:.1f} s)"
    )
    if result.calibration:
        c = result.calibration
        line += f"; calibrated ({c['method']}): ECE {c['ece_before']:.3f} -> {c['ece_after']:.3f}"
    if result.smoothing:
        m = result.smoothing
        line += (
            f"; smoothed ({m['mode']}): accuracy {m['accuracy']:.3f}, macro-F1 {m['macro_f1']:.3f}"
        )
    if result.selection:
        chosen = result.selection["final"]
        line += f"; channel groups ({result.selection['method']}): {', '.join(chosen['groups'])}"
    if result.untestable:
        line += "; left out, untestable: " + "; ".join(u.describe() for u in result.untestable)
    return line


def _names(dataset: Any, positions: npt.NDArray[np.int64]) -> tuple[str, ...]:
    column = "log_name" if dataset.info.spec.split_by == "run" else "group"
    values = dataset.segments.column(column).take(pa.array(positions)).to_pylist()
    return tuple(sorted({str(v) for v in values}))


def untestable_parts(dataset: Any, keep: npt.NDArray[np.int64] | None = None) -> list[Untestable]:
    """Every (fold, class) whose test part holds a class its training part lacks, among the
    segments at positions `keep` (default: all)."""
    positions = np.arange(len(dataset.y)) if keep is None else np.asarray(keep)
    y, folds = dataset.y[positions], dataset.folds[positions]
    out = []
    for fold in sorted(set(folds.tolist())):
        test = folds == fold
        unseen = set(y[test].tolist()) - set(y[~test].tolist())
        for code in sorted(unseen, key=lambda c: dataset.classes[c]):
            where = positions[test & (y == code)]
            groups = tuple(sorted(set(dataset.groups[where].tolist())))
            out.append(
                Untestable(fold, dataset.classes[code], groups, _names(dataset, where), len(where))
            )
    return out


def _untestable_error(dataset: Any, part: Untestable) -> TrainError:
    single = len(set(dataset.groups[dataset.y == dataset.classes.index(part.label)].tolist()))
    fix = "more runs of that class" if single == 1 else "fewer folds or more runs of that class"
    return TrainError(
        f"dataset {dataset.ref}: fold {part.fold} tests class {part.label} "
        f"({', '.join(part.names)}), which its training part lacks; use {fix}, or pass "
        "--allow-untestable to score the other classes and report its segments as untestable"
    )


def check_trainable(
    dataset: Any,
    pipeline: str,
    *,
    allow_untestable: bool = False,
    keep: npt.NDArray[np.int64] | None = None,
) -> list[Untestable]:
    """Every reason the job would fail, found before fitting anything; returns the untestable
    parts that `allow_untestable` lets through (refused otherwise)."""
    from terrainlog.models.registry import required_channels

    try:
        required_channels(pipeline).check(pipeline, dataset.channel_names)
    except ValueError as exc:  # MissingChannelsError, or an unknown pipeline
        raise TrainError(f"dataset {dataset.ref}: {exc}") from exc
    positions = np.arange(len(dataset.y)) if keep is None else np.asarray(keep)
    y, folds = dataset.y[positions], dataset.folds[positions]
    present = sorted(set(y.tolist()))
    if len(present) < 2:
        only = dataset.classes[present[0]] if present else "none"
        raise TrainError(
            f"dataset {dataset.ref} has one class ({only}) with whole segments"
            "; a classifier needs at least two"
        )
    if len(set(folds.tolist())) < 2:
        raise TrainError(
            f"dataset {dataset.ref} has one fold: out-of-fold scores need at least two groups "
            "of its split: add runs and make a new version"
        )
    for fold in sorted(set(folds.tolist())):
        in_train = {dataset.classes[i] for i in set(y[folds != fold].tolist())}
        if len(in_train) < 2:
            raise TrainError(
                f"dataset {dataset.ref}: fold {fold} leaves one class "
                f"({', '.join(sorted(in_train)) or 'none'}) to train on"
            )
    parts = untestable_parts(dataset, positions)
    if parts and not allow_untestable:
        raise _untestable_error(dataset, parts[0])
    return parts


def _fit(estimator: Any, X: Any, y: Any, groups: Any, steps: Any = None) -> Any:
    """Fit with the run ids where the estimator takes them, and the step labels (-1: none)
    where it is a per-step pipeline and the dataset has them."""
    extra: dict[str, Any] = {}
    if "groups" in inspect.signature(estimator.fit).parameters:
        extra["groups"] = groups
    if steps is not None and get_tags(type(estimator))["per_step"]:
        extra["step_labels"], extra["step_valid"] = steps, steps >= 0
    return estimator.fit(X, y, **extra)


def predict_steps(model: Any, X: Any, segment_codes: npt.NDArray[np.int64]) -> Any:
    """Every step's predicted class code: the per-step pipeline's own, otherwise each step
    takes its segment's prediction (`segment_codes`)."""
    if get_tags(type(model))["per_step"]:
        return np.asarray(model.predict_steps(X), dtype=np.int64)
    return np.repeat(np.asarray(segment_codes, dtype=np.int64)[:, None], X.shape[-1], axis=1)


def score_steps(
    true: npt.NDArray[np.int64], predicted: npt.NDArray[np.int64], classes: tuple[str, ...]
) -> Metrics | None:
    """Metrics over the labelled steps (true >= 0); None when no step has a label."""
    labelled = true >= 0
    if not labelled.any():
        return None
    return score(true[labelled], predicted[labelled], classes)


def _settings(
    pipeline: str, params: dict[str, str], seed: int, dataset: Any, say: Callable[[str], None]
) -> dict[str, Any]:
    """The pipeline's parameters: as given, the seed, and the version's sample rate where
    the pipeline takes one and none was given."""
    from terrainlog.models.registry import RATE_PARAM, pipeline_params

    known = pipeline_params(pipeline)
    settings: dict[str, Any] = dict(params)
    if "random_state" in known and "random_state" not in settings:
        settings["random_state"] = seed
    if RATE_PARAM in known and RATE_PARAM not in settings:
        rate = getattr(dataset.info, "rate_hz", None)
        if rate is not None and dataset.info.resample in ("none", PAD):  # their own samples
            settings[RATE_PARAM] = float(rate)
        else:
            why = "no single sample rate" if rate is None else "segments resampled to one length"
            default = known[RATE_PARAM][1]
            say(
                f"dataset {dataset.ref} has {why}; {RATE_PARAM} is the default {default:g} Hz "
                f"(give --param {RATE_PARAM}=HZ)"
            )
    return settings


def _taxonomy_settings(
    store: Store, pipeline: str, params: dict[str, str], dataset: Any
) -> dict[str, Any]:
    """`class_head` from the store's taxonomy (the classes its labellers see), where the
    pipeline has a class head, none was given and the store has a taxonomy of its own."""
    from terrainlog.labels.taxonomy import load_taxonomy, taxonomy_path
    from terrainlog.models.registry import pipeline_params

    path = taxonomy_path(store)
    if "class_head" not in pipeline_params(pipeline) or "class_head" in params:
        return {}
    if not path.is_file():
        return {}
    from terrainlog.models.sailr_cnn import class_head_of

    return {"class_head": class_head_of(load_taxonomy(path), dataset.classes)}


def _whole_segments(dataset: Any, say: Callable[[str], None]) -> npt.NDArray[np.int64]:
    """Positions of the segments whose samples are all valid (pipelines take no NaN); a
    padded version's tails (`--resample pad`) are the sequences' end marks, not invalid."""
    keep = np.flatnonzero(_valid_or_padding(dataset).all(axis=1))
    if len(keep) < len(dataset.y):
        say(f"{len(dataset.y) - len(keep)} segments with invalid samples left out")
    return keep


def _valid_or_padding(dataset: Any) -> npt.NDArray[np.bool_]:
    """(segments, samples): valid samples, and the NaN tail of a padded version's segments."""
    valid: npt.NDArray[np.bool_] = dataset.valid
    if getattr(dataset.info, "resample", None) != PAD:
        return valid
    own = own_steps(dataset.segments.column("samples").to_numpy(), valid.shape[1])
    return valid | ~own


def _check_takes_padding(dataset: Any, pipeline: str, built: Any) -> None:
    """Refuse a pipeline that would read a padded version's NaN tails as missing samples."""
    if getattr(dataset.info, "resample", None) == PAD and not get_tags(type(built))["per_step"]:
        raise TrainError(
            f"dataset {dataset.ref} pads its shorter segments with a NaN tail (--resample "
            f"pad), which only the per-step pipelines read as a sequence's end; {pipeline} "
            "is not one (see `terrainlog pipelines`), so make a version with --resample "
            "linear for it"
        )


@dataclass
class _OutOfFold:
    predicted: npt.NDArray[np.int64]
    confidence: npt.NDArray[np.float64]
    scored: npt.NDArray[np.bool_]
    fold_metrics: list[Metrics]
    fit_seconds: float
    steps_predicted: npt.NDArray[np.int64] | None = None  # (segments, samples), step targets
    step_fold_metrics: list[Metrics] = field(default_factory=list)
    fit_cpu_seconds: float = 0.0
    log_scores: npt.NDArray[np.float64] | None = None  # (segments, classes), with job.scores
    inner: dict[Any, FoldResult] = field(default_factory=dict)  # fold-pair fits
    calibrated: npt.NDArray[np.float64] | None = None  # calibrated confidence (--calibrate)
    smoothed: npt.NDArray[np.int64] | None = None  # smoothed predictions (--smooth)
    smoothed_confidence: npt.NDArray[np.float64] | None = None
    selections: dict[Any, dict[str, Any]] = field(default_factory=dict)  # fold (None: final)


@dataclass(frozen=True)
class FoldJob:
    """What every fold task shares: the pipeline, its settings and the kept segments' arrays.
    A task fits one outer fold (or, fold None, the final model on everything)."""

    pipeline: str
    channel_names: tuple[str, ...]
    settings: dict[str, Any]
    seed: int
    X: Any
    y: npt.NDArray[np.int64]
    groups: npt.NDArray[Any]
    folds: npt.NDArray[np.int64]
    steps: npt.NDArray[np.int64] | None
    n_classes: int = 0  # the dataset's classes (codes 0..n_classes-1), with scores
    scores: bool = False  # also give every class's log score, and fit the fold pairs
    select: str = "none"  # --select-channels: forward | backward on inner folds of each fit
    select_folds: int = 3  # ... with this many run-wise inner folds

    def build(self) -> Any:
        from terrainlog.models.registry import make_pipeline

        return make_pipeline(self.pipeline, self.channel_names, **self.settings)


@dataclass
class FoldResult:
    """A fold task's output: the test positions' predictions, or the final model."""

    fold: int | None
    test_idx: npt.NDArray[np.int64]
    labels: npt.NDArray[np.int64]
    confidence: npt.NDArray[np.float64]
    steps_predicted: npt.NDArray[np.int64] | None
    fit_seconds: float
    model: Any = None  # the final fit's only
    cpu_seconds: float = 0.0  # the fit's CPU time: see fit_fold
    log_scores: npt.NDArray[np.float64] | None = None  # (test segments, classes): job.scores
    pair: tuple[int, int] | None = None  # an inner fit's two left-out folds
    selection: dict[str, Any] | None = None  # --select-channels: what this fit chose


def fit_fold(fold: int | tuple[int, int] | None, job: FoldJob) -> FoldResult:
    """One task of a train: fit outer fold `fold` and predict its test part, or fit the final
    model (fold None), or (a pair of folds, with `job.scores`) fit on every other fold and
    predict the pair's segments: the inner out-of-fold predictions that calibration and
    smoothing choose on. The global random generators are seeded from the run's seed and the
    fold, so a fold gives the same model in any process, in any order.

    The fit's wall seconds and its CPU seconds are measured around the fit alone: the CPU
    time of the process that runs the task (every thread of it: BLAS, numba) plus that of
    child processes the fit started and waited for. Work a fit hands to an engine's other
    workers (CMA-ES candidates) is not counted."""
    if isinstance(fold, tuple):
        return _fit_pair(fold, job)
    _seed_globals(job.seed, -1 if fold is None else fold)
    train_idx = np.arange(len(job.y)) if fold is None else np.flatnonzero(job.folds != fold)
    test_idx = np.zeros(0, np.int64) if fold is None else np.flatnonzero(job.folds == fold)
    steps = None if job.steps is None else job.steps[train_idx]
    started, cpu_started = time.perf_counter(), _cpu_now()
    model, selection = _fit_job(job, train_idx, steps)
    seconds, cpu = time.perf_counter() - started, _cpu_now() - cpu_started
    if fold is None:
        empty = np.zeros(0, np.int64)
        return FoldResult(
            None, empty, empty, np.zeros(0), None, seconds, model, cpu, selection=selection
        )
    log_scores = None
    if job.scores:
        from terrainlog.models.calibration import class_scores

        labels, log_scores = class_scores(model, job.X[test_idx], job.n_classes)
        confidence = np.exp(log_scores[np.arange(len(labels)), labels])
    else:
        labels, confidence = model.predict_confidence(job.X[test_idx])
    steps_predicted = None
    if job.steps is not None:
        steps_predicted = predict_steps(model, job.X[test_idx], labels)
    labels = np.asarray(labels, dtype=np.int64)
    confidence = np.asarray(confidence, dtype=np.float64)
    return FoldResult(
        fold,
        test_idx,
        labels,
        confidence,
        steps_predicted,
        seconds,
        None,
        cpu,
        log_scores,
        selection=selection,
    )


def _fit_job(
    job: FoldJob, train_idx: npt.NDArray[np.int64], steps: Any = None
) -> tuple[Any, dict[str, Any] | None]:
    """The job's pipeline fitted on the segments at `train_idx`; with `job.select`, on the
    channel groups chosen on inner run-wise folds of those segments alone
    (`models.channel_select`), and what was chosen."""
    X, y, groups = job.X[train_idx], job.y[train_idx], job.groups[train_idx]
    if job.select == "none":
        return _fit(job.build(), X, y, groups, steps), None
    from terrainlog.models.channel_select import fit_selected
    from terrainlog.models.registry import make_pipeline

    def build(names: tuple[str, ...]) -> Any:
        return make_pipeline(job.pipeline, names, **job.settings)

    model, selection = fit_selected(
        build,
        X,
        y,
        groups,
        job.channel_names,
        method=job.select,
        folds=job.select_folds,
        seed=job.seed,
        fit=_fit,
    )
    return model, selection.as_json()


def _fit_pair(pair: tuple[int, int], job: FoldJob) -> FoldResult:
    """Fit on every fold but the two of `pair` and give the pair's segments' log scores; a
    training part with fewer than two classes gives no predictions (empty)."""
    from terrainlog.models.calibration import class_scores

    _seed_globals(job.seed, 1000 + 100 * pair[0] + pair[1])
    inside = np.isin(job.folds, pair)
    train_idx, test_idx = np.flatnonzero(~inside), np.flatnonzero(inside)
    empty = np.zeros(0, np.int64)
    if len(set(job.y[train_idx].tolist())) < 2:
        return FoldResult(None, empty, empty, np.zeros(0), None, 0.0, None, 0.0, None, pair)
    started, cpu_started = time.perf_counter(), _cpu_now()
    model, _ = _fit_job(job, train_idx)
    seconds, cpu = time.perf_counter() - started, _cpu_now() - cpu_started
    labels, log_scores = class_scores(model, job.X[test_idx], job.n_classes)
    confidence = np.exp(log_scores[np.arange(len(labels)), labels])
    return FoldResult(
        None, test_idx, labels, confidence, None, seconds, None, cpu, log_scores, pair
    )


def _cpu_now() -> float:
    """CPU seconds so far of this process (all its threads) and its waited-for children."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _seed_globals(seed: int, fold: int) -> None:
    """Seed Python's, numpy's and (where loaded) torch's global generators for one fold."""
    import random
    import sys

    value = int.from_bytes(hashlib.sha256(f"{seed}/{fold}".encode()).digest()[:4], "little")
    random.seed(value)
    np.random.seed(value)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.manual_seed(value)


def _cross_validate(
    job: FoldJob,
    classes: tuple[str, ...],
    untestable: list[Untestable],
    engine: Engine,
    say: Callable[[str], None],
    *,
    on_step: Callable[[int, int], None] | None = None,
) -> tuple[_OutOfFold, Any]:
    """The outer folds and the final fit as tasks of `engine`; the out-of-fold predictions
    put together in fold order, and the final model."""
    y, steps = job.y, job.steps
    out = _OutOfFold(
        np.full(len(y), -1, dtype=np.int64),
        np.full(len(y), np.nan),
        np.ones(len(y), dtype=bool),
        [],
        0.0,
    )
    if steps is not None:
        out.steps_predicted = np.full(steps.shape, -1, dtype=np.int64)
    if job.scores:
        out.log_scores = np.full((len(y), job.n_classes), np.nan)
    outer = sorted(set(job.folds.tolist()))
    tasks: list[int | tuple[int, int] | None] = [*outer, None]
    if job.scores:  # inner fits: each pair of folds left out serves both as an inner fold
        tasks += [(f, g) for i, f in enumerate(outer) for g in outer[i + 1 :]]
    results: dict[Any, FoldResult] = {}
    for _, result in engine.map(fit_fold, tasks, (job,)):
        key = result.pair if result.pair is not None else result.fold
        if result.pair is not None:
            say(f"inner fit without folds {result.pair[0]} and {result.pair[1]}")
            out.inner[result.pair] = result
        else:
            say("final model on every fold" if result.fold is None else f"fold {result.fold}")
        results[key] = result
        if result.pair is None and result.selection is not None:
            out.selections[result.fold] = result.selection
        if on_step:
            on_step(len(results), len(tasks))
    for fold in outer:
        _score_fold(out, results[fold], job, classes, untestable)
    return out, results[None].model


def _score_fold(
    out: _OutOfFold,
    result: FoldResult,
    job: FoldJob,
    classes: tuple[str, ...],
    untestable: list[Untestable],
) -> None:
    """Put one fold's predictions into `out` and score the fold."""
    y, steps, test_idx = job.y, job.steps, result.test_idx
    out.fit_seconds += result.fit_seconds
    out.fit_cpu_seconds += result.cpu_seconds
    out.predicted[test_idx], out.confidence[test_idx] = result.labels, result.confidence
    if out.log_scores is not None and result.log_scores is not None:
        out.log_scores[test_idx] = result.log_scores
    lacking = [classes.index(u.label) for u in untestable if u.fold == result.fold]
    out.scored[test_idx] = ~np.isin(y[test_idx], lacking)
    scored = test_idx[out.scored[test_idx]]
    if len(scored):
        out.fold_metrics.append(score(y[scored], out.predicted[scored], classes))
    if steps is not None and out.steps_predicted is not None and result.steps_predicted is not None:
        out.steps_predicted[test_idx] = result.steps_predicted
        fold_steps = score_steps(steps[scored], out.steps_predicted[scored], classes)
        if fold_steps is not None:
            out.step_fold_metrics.append(fold_steps)


def _steps_of(dataset: Any, keep: npt.NDArray[np.int64]) -> npt.NDArray[np.int64] | None:
    step_y = getattr(dataset, "step_y", None)
    return None if step_y is None else np.asarray(step_y[keep], dtype=np.int64)


def train(
    store: Store,
    dataset_ref: str,
    pipeline: str,
    params: dict[str, str],
    *,
    seed: int = 0,
    allow_untestable: bool = False,
    progress: Callable[[str], None] | None = None,
    engine: Engine | None = None,
    on_step: Callable[[int, int], None] | None = None,
    calibrate: str = "none",
    smooth: str = "none",
    select_channels: str = "none",
    select_folds: int = 3,
) -> RunResult:
    """Cross-validate on the dataset's folds, then fit on everything and record the run.

    `select_channels` (forward, backward; default none) fits each outer fold's model and
    the final one on the channel groups chosen on `select_folds` run-wise inner folds of
    that fit's own training segments (`models/channel_select.py`); the run records each
    fit's choice in its metrics JSON (`channel_selection`).

    `calibrate` (temperature, isotonic; default none) fits a calibrator of the confidences
    and `smooth` (hmm: forward-backward; hmm-online: forward filtering) an HMM over each
    run's consecutive segments, both chosen on inner folds (`evaluation/confidence.py`);
    the run records them in its metrics JSON (`calibration`, `smoothing`), beside the
    unsmoothed, uncalibrated scores, and `predict` applies the final calibrator.

    Segments with invalid samples are left out. A fold that tests a class its training part
    lacks is refused, unless `allow_untestable`: then that class's segments in that fold are
    predicted but not scored, and the run records them as untestable. The folds and the
    final fit are tasks of `engine` (default: one after the other in this process); an
    engine given is also the one searches inside a fit use (CMA-ES candidates). Each fold is
    seeded from `seed` and its number, so every engine gives the same metrics. `on_step`
    is told (fits done, fits in all) as each fold's fit and the final one finish.
    """
    from terrainlog.datasets import load_dataset
    from terrainlog.models.registry import make_pipeline

    def say(text: str) -> None:
        if progress:
            progress(text)

    _check_options(calibrate, smooth)
    _check_selection(select_channels, select_folds)
    dataset = load_dataset(store, dataset_ref)
    keep = _whole_segments(dataset, say)
    untestable = check_trainable(dataset, pipeline, allow_untestable=allow_untestable, keep=keep)
    for part in untestable:
        say(f"untestable, not scored: {part.describe()}")
    settings = _settings(pipeline, params, seed, dataset, say)
    settings.update(_taxonomy_settings(store, pipeline, params, dataset))

    try:
        built = make_pipeline(pipeline, dataset.channel_names, **settings)  # bad params fail
    except ValueError as exc:
        raise TrainError(str(exc)) from exc
    _check_takes_padding(dataset, pipeline, built)
    if select_channels != "none" and get_tags(type(built))["per_step"]:
        raise TrainError(
            f"--select-channels: {pipeline} is a per-step pipeline, whose step labels the "
            "inner folds do not score; choose its channels with --channels"
        )
    job = FoldJob(
        pipeline,
        tuple(dataset.channel_names),
        settings,
        seed,
        _per_log(dataset, keep, settings),
        dataset.y[keep],
        dataset.groups[keep],
        dataset.folds[keep],
        _steps_of(dataset, keep),
        len(dataset.classes),
        calibrate != "none" or smooth != "none",
        select=select_channels,
        select_folds=select_folds,
    )
    if job.scores and len(set(job.folds.tolist())) < 3:
        raise TrainError(
            f"dataset {dataset.ref} has {len(set(job.folds.tolist()))} folds: --calibrate and "
            "--smooth choose on inner folds of each training part, which needs at least 3"
        )
    runner = engine or LocalEngine(1)
    with using(engine) if engine is not None else contextlib.nullcontext():
        oof, final = _cross_validate(job, dataset.classes, untestable, runner, say, on_step=on_step)
        described = runner.describe()
    y, steps = job.y, job.steps
    pooled = score(y[oof.scored], oof.predicted[oof.scored], dataset.classes)
    step_pooled = None
    if steps is not None and oof.steps_predicted is not None:
        step_pooled = score_steps(
            steps[oof.scored], oof.steps_predicted[oof.scored], dataset.classes
        )
    adjusted = (
        _adjust(dataset, keep, job, oof, calibrate=calibrate, smooth=smooth) if job.scores else None
    )
    if adjusted is not None:
        oof.calibrated = adjusted.calibrated
        oof.smoothed, oof.smoothed_confidence = adjusted.smoothed, adjusted.smoothed_confidence
    recorded = {k: v for k, v in settings.items() if k != "random_state" or k in params}
    _stamp_per_log(final, settings)
    run_id, model_sha = _record(
        store,
        dataset,
        pipeline=pipeline,
        params=recorded,
        seed=seed,
        final=final,
        keep=keep,
        oof=oof,
        pooled=pooled,
        untestable=untestable,
        step_pooled=step_pooled,
        engine=described,
        adjusted=adjusted,
        selection=_selection_record(job, oof),
    )
    return RunResult(
        run_id,
        dataset.ref,
        pipeline,
        pooled,
        oof.fold_metrics,
        oof.fit_seconds,
        model_sha,
        untestable,
        len(dataset.y) - len(keep),
        step_pooled,
        oof.step_fold_metrics,
        described,
        oof.fit_cpu_seconds,
        None if adjusted is None else adjusted.calibration,
        None if adjusted is None else adjusted.smoothing,
        _selection_record(job, oof),
    )


def _per_log(dataset: Any, keep: npt.NDArray[np.int64], settings: dict[str, Any]) -> Any:
    """The kept segments' X, each log's rows normalised by that log's own kept segments
    where the settings ask for it (`--param per_log=centre|standard`; models.per_log)."""
    from terrainlog.models.per_log import normalise_logs, settings_mode

    mode = settings_mode(settings)
    if mode == "none":
        return dataset.X[keep]
    logs = np.asarray(dataset.segments.column("log_id").take(pa.array(keep)).to_pylist())
    return normalise_logs(dataset.X[keep], logs, mode)


def _stamp_per_log(model: Any, settings: dict[str, Any]) -> None:
    """The final model records its per-log mode (`per_log_`), which predict applies; a
    model trained without one is left as before (its file hashes as before)."""
    from terrainlog.models.per_log import PER_LOG, settings_mode

    mode = settings_mode(settings)
    if mode != "none":
        setattr(model, f"{PER_LOG}_", mode)


def _check_selection(method: str, folds: int) -> None:
    from terrainlog.models.channel_select import METHODS

    if method not in METHODS:
        raise TrainError(f"--select-channels {method}: expected one of {', '.join(METHODS)}")
    if folds < 2:
        raise TrainError(f"--select-folds {folds}: channel selection needs at least 2")


def _selection_record(job: FoldJob, oof: _OutOfFold) -> dict[str, Any] | None:
    """What --select-channels chose: the final model's selection and each outer fold's."""
    if job.select == "none" or None not in oof.selections:
        return None
    folds = sorted(k for k in oof.selections if k is not None)
    return {
        "method": job.select,
        "inner_folds": job.select_folds,
        "final": oof.selections[None],
        "folds": [{"fold": int(k), **oof.selections[k]} for k in folds],
    }


def run_selection(row: dict[str, Any]) -> dict[str, Any] | None:
    """The channel selection a runs-table row records (`--select-channels`), or None."""
    value = json.loads(row["metrics"]).get(SELECTION_KEY)
    return value if isinstance(value, dict) else None


def _check_options(calibrate: str, smooth: str) -> None:
    from terrainlog.models.calibration import METHODS
    from terrainlog.models.smoothing import MODES

    if calibrate not in METHODS:
        raise TrainError(f"--calibrate {calibrate}: expected one of {', '.join(METHODS)}")
    if smooth not in MODES:
        raise TrainError(f"--smooth {smooth}: expected one of {', '.join(MODES)}")


def _adjust(
    dataset: Any, keep: npt.NDArray[np.int64], job: FoldJob, oof: _OutOfFold, **options: str
) -> Any:
    """Calibrate and smooth the out-of-fold predictions on inner folds (see
    `terrainlog.evaluation.confidence`); each log's kept segments in time order are a run."""
    from terrainlog.evaluation.confidence import InnerPredictions, calibrate_and_smooth
    from terrainlog.models.smoothing import chains

    segments = dataset.segments
    logs = np.asarray(segments.column("log_id").take(pa.array(keep)).to_pylist())
    names = segments.column("log_name").take(pa.array(keep)).to_pylist()
    starts = segments.column("start_ns").take(pa.array(keep)).to_numpy()
    runs = chains(logs, starts)
    assert oof.log_scores is not None
    inner = {
        pair: InnerPredictions(r.test_idx, r.log_scores)
        for pair, r in oof.inner.items()
        if r.log_scores is not None
    }
    return calibrate_and_smooth(
        y=job.y,
        folds=job.folds,
        predicted=oof.predicted,
        log_scores=oof.log_scores,
        scored=oof.scored,
        inner=inner,
        chains=runs,
        chain_names=[str(names[c[0]]) for c in runs],
        classes=tuple(dataset.classes),
        calibrate=options["calibrate"],
        smooth=options["smooth"],
    )


def _record(
    store: Store,
    dataset: Any,
    *,
    pipeline: str,
    params: dict[str, Any],
    seed: int,
    final: Any,
    keep: npt.NDArray[np.int64],
    oof: _OutOfFold,
    pooled: Metrics,
    untestable: list[Untestable],
    step_pooled: Metrics | None = None,
    engine: dict[str, Any] | None = None,
    adjusted: Any = None,
    selection: dict[str, Any] | None = None,
) -> tuple[str, str]:
    """Place the model and the predictions and append the run in one store transaction;
    returns (run id, model sha). The engine the folds ran on (`Engine.describe`) goes into
    the metrics JSON under ENGINE_KEY: the runs table has no column of its own for it."""
    from terrainlog.models.persist import save_model

    run_id = uuid.uuid4().hex[:12]
    metrics = {
        **pooled.as_json(),
        "untestable": [u.as_json() for u in untestable],
        "left_out_invalid": int(len(dataset.y) - len(keep)),
        ENGINE_KEY: engine or LocalEngine(1).describe(),
        CPU_KEY: oof.fit_cpu_seconds,
    }
    if step_pooled is not None:
        metrics["steps"] = step_pooled.as_json()
        metrics["step_folds"] = [m.as_json() for m in oof.step_fold_metrics]
    if adjusted is not None and adjusted.calibration is not None:
        metrics[CALIBRATION_KEY] = adjusted.calibration
    if adjusted is not None and adjusted.smoothing is not None:
        metrics[SMOOTHING_KEY] = adjusted.smoothing
    if selection is not None:
        metrics[SELECTION_KEY] = selection
    # One transaction: a kill leaves neither an orphan model object nor a run without one.
    with store.staging() as staging, store.transaction(f"train run {run_id}") as tx:
        model_path = staging / "model.skops"
        model_sha = tx.place_object(model_path, save_model(final, model_path))
        predictions_sha = tx.place_object(_predictions(staging, dataset, keep, oof))
        row = {
            "run_id": run_id,
            "created_at": datetime.now(UTC),
            "dataset": dataset.ref,
            "dataset_sha256": dataset.index_sha256,
            "pipeline": pipeline,
            "params": json.dumps(params, sort_keys=True),
            "seed": seed,
            "split": _split_text(dataset, untestable),
            "classes": list(dataset.classes),
            "metrics": json.dumps(metrics),
            "fold_metrics": json.dumps([m.as_json() for m in oof.fold_metrics]),
            "fit_seconds": oof.fit_seconds,
            "model_sha256": model_sha,
            "predictions_sha256": predictions_sha,
            "terrainlog_version": terrainlog.__version__,
        }
        tx.append(store.runs, [row])
    return run_id, model_sha


def _split_text(dataset: Any, untestable: list[Untestable]) -> str:
    """How the folds were made, and what was left unscored, in words a report can print."""
    text = _folds_text(dataset)
    if untestable:
        text += "; untestable, not scored: " + "; ".join(u.describe() for u in untestable)
    return text


def _folds_text(dataset: Any) -> str:
    spec = dataset.info.spec
    groups = len(set(dataset.groups.tolist()))
    if spec.split_by == SEGMENT:
        return (
            f"{spec.folds} folds, segment-wise (window-wise): segments of one run on both "
            f"sides, optimistic, for comparison with papers only; seed {spec.seed}"
        )
    return (
        f"{spec.folds} folds grouped by {spec.split_by} ({groups} groups, none on both "
        f"sides), seed {spec.seed}"
    )


def _predictions(staging: Path, dataset: Any, keep: Any, oof: _OutOfFold) -> Path:
    """Out-of-fold predictions beside the truth, for evaluate and report; `scored` is false
    for the segments of untestable classes."""
    table = pa.table(
        {
            "segment_id": dataset.segments.column("segment_id").take(pa.array(keep)),
            "group": pa.array(dataset.groups[keep].tolist()),
            "fold": pa.array(dataset.folds[keep].tolist(), pa.int64()),
            "true": pa.array(dataset.y[keep].tolist(), pa.int64()),
            "predicted": pa.array(oof.predicted.tolist(), pa.int64()),
            "confidence": pa.array(oof.confidence.tolist(), pa.float64()),
            "scored": pa.array(oof.scored.tolist(), pa.bool_()),
        }
    )
    if oof.calibrated is not None:
        table = table.append_column("calibrated", pa.array(oof.calibrated.tolist(), pa.float64()))
    if oof.smoothed is not None and oof.smoothed_confidence is not None:
        table = table.append_column("smoothed", pa.array(oof.smoothed.tolist(), pa.int64()))
        table = table.append_column(
            "smoothed_confidence", pa.array(oof.smoothed_confidence.tolist(), pa.float64())
        )
    steps = _steps_of(dataset, keep)
    if steps is not None and oof.steps_predicted is not None:
        kind = pa.list_(pa.int16())
        table = table.append_column("steps_true", pa.array(steps.tolist(), kind))
        table = table.append_column("steps_predicted", pa.array(oof.steps_predicted.tolist(), kind))
    path = staging / "predictions.parquet"
    pq.write_table(table, path)
    return path
