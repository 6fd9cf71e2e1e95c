"""`terrainlog train`: fit a pipeline on a pinned dataset version, score it on the version's
run-wise folds, store the model and the out-of-fold predictions, and record the run."""

from __future__ import annotations

import inspect
import json
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

import terrainlog
from terrainlog.datasets.index import SEGMENT
from terrainlog.errors import TerrainlogError
from terrainlog.evaluation import Metrics, score
from terrainlog.store import Store

__all__ = ["RunResult", "TrainError", "check_trainable", "train"]


class TrainError(TerrainlogError):
    """A training job that cannot run; raised before any fitting starts."""


@dataclass
class RunResult:
    run_id: str
    dataset: str
    pipeline: str
    metrics: Metrics
    fold_metrics: list[Metrics]
    fit_seconds: float
    model_sha256: str


def check_trainable(dataset: Any, pipeline: str) -> None:
    """Every reason the job would fail, found before fitting anything."""
    from terrainlog.models.registry import required_channels

    try:
        required_channels(pipeline).check(pipeline, dataset.channel_names)
    except ValueError as exc:  # MissingChannelsError, or an unknown pipeline
        raise TrainError(f"dataset {dataset.ref}: {exc}") from exc
    present = sorted(set(dataset.y.tolist()))
    if len(present) < 2:
        raise TrainError(
            f"dataset {dataset.ref} has one class ({dataset.classes[present[0]]})"
            "; a classifier needs at least two"
        )
    for fold in sorted(set(dataset.folds.tolist())):
        train_idx, test_idx = dataset.fold_split(fold)
        in_train = {dataset.classes[i] for i in set(dataset.y[train_idx].tolist())}
        if len(in_train) < 2:
            raise TrainError(
                f"dataset {dataset.ref}: fold {fold} leaves one class "
                f"({', '.join(sorted(in_train))}) to train on"
            )
        unseen = {dataset.classes[i] for i in set(dataset.y[test_idx].tolist())} - in_train
        if unseen:
            raise TrainError(
                f"dataset {dataset.ref}: fold {fold} tests class "
                f"{', '.join(sorted(unseen))}, which its training part lacks; "
                "use fewer folds or more runs of that class"
            )


def _fit(estimator: Any, X: Any, y: Any, groups: Any) -> Any:
    if "groups" in inspect.signature(estimator.fit).parameters:
        return estimator.fit(X, y, groups=groups)
    return estimator.fit(X, y)


def _confidence(estimator: Any, X: Any, predicted: npt.NDArray[np.int64]) -> Any:
    if hasattr(estimator, "predict_proba"):
        try:
            return np.asarray(estimator.predict_proba(X)).max(axis=1)
        except (AttributeError, NotImplementedError):
            pass
    return np.full(len(predicted), np.nan)


def train(
    store: Store,
    dataset_ref: str,
    pipeline: str,
    params: dict[str, str],
    *,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> RunResult:
    """Cross-validate on the dataset's folds, then fit on everything and record the run."""
    from terrainlog.datasets import load_dataset
    from terrainlog.models.persist import save_model
    from terrainlog.models.registry import make_pipeline, pipeline_params

    dataset = load_dataset(store, dataset_ref)
    check_trainable(dataset, pipeline)

    settings: dict[str, Any] = dict(params)
    if "random_state" in pipeline_params(pipeline) and "random_state" not in settings:
        settings["random_state"] = seed

    def build() -> Any:
        return make_pipeline(pipeline, dataset.channel_names, **settings)

    try:
        build()  # bad parameters fail here, before any fitting
    except ValueError as exc:
        raise TrainError(str(exc)) from exc
    keep = np.flatnonzero(dataset.valid.all(axis=1))  # pipelines take no NaN: whole segments
    if len(keep) < len(dataset.y) and progress:
        progress(f"{len(dataset.y) - len(keep)} segments with invalid samples left out")
    X, y = dataset.X[keep], dataset.y[keep]
    groups, folds = dataset.groups[keep], dataset.folds[keep]
    predicted = np.full(len(y), -1, dtype=np.int64)
    confidence = np.full(len(y), np.nan)
    fold_metrics, fit_seconds = [], 0.0
    for fold in sorted(set(folds.tolist())):
        if progress:
            progress(f"fold {fold}")
        train_idx, test_idx = np.flatnonzero(folds != fold), np.flatnonzero(folds == fold)
        started = time.perf_counter()
        model = _fit(build(), X[train_idx], y[train_idx], groups[train_idx])
        fit_seconds += time.perf_counter() - started
        predicted[test_idx] = model.predict(X[test_idx])
        confidence[test_idx] = _confidence(model, X[test_idx], predicted[test_idx])
        fold_metrics.append(score(y[test_idx], predicted[test_idx], dataset.classes))
    pooled = score(y, predicted, dataset.classes)
    if progress:
        progress("final model on every fold")
    final = _fit(build(), X, y, groups)
    run_id = uuid.uuid4().hex[:12]
    with store.staging() as staging:
        model_path = staging / "model.skops"
        save_model(final, model_path)
        model_sha = store.put_object(model_path)
        predictions_sha = store.put_object(
            _predictions(staging, dataset, keep, predicted, confidence)
        )
    store.runs.append(
        [
            {
                "run_id": run_id,
                "created_at": datetime.now(UTC),
                "dataset": dataset.ref,
                "dataset_sha256": dataset.index_sha256,
                "pipeline": pipeline,
                "params": json.dumps(params, sort_keys=True),
                "seed": seed,
                "split": _split_text(dataset),
                "classes": list(dataset.classes),
                "metrics": json.dumps(pooled.as_json()),
                "fold_metrics": json.dumps([m.as_json() for m in fold_metrics]),
                "fit_seconds": fit_seconds,
                "model_sha256": model_sha,
                "predictions_sha256": predictions_sha,
                "terrainlog_version": terrainlog.__version__,
            }
        ],
        f"train {pipeline} on {dataset.ref}",
    )
    return RunResult(run_id, dataset.ref, pipeline, pooled, fold_metrics, fit_seconds, model_sha)


def _split_text(dataset: Any) -> str:
    """How the folds were made, in words a report can print."""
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


def _predictions(staging: Path, dataset: Any, keep: Any, predicted: Any, confidence: Any) -> Path:
    """Out-of-fold predictions beside the truth, for evaluate and report."""
    table = pa.table(
        {
            "segment_id": dataset.segments.column("segment_id").take(pa.array(keep)),
            "group": pa.array(dataset.groups[keep].tolist()),
            "fold": pa.array(dataset.folds[keep].tolist(), pa.int64()),
            "true": pa.array(dataset.y[keep].tolist(), pa.int64()),
            "predicted": pa.array(predicted.tolist(), pa.int64()),
            "confidence": pa.array(confidence.tolist(), pa.float64()),
        }
    )
    path = staging / "predictions.parquet"
    pq.write_table(table, path)
    return path
