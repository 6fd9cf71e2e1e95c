"""Sensor-group ablation (seed 004's tables III and V): the same pipelines on named groups of
X's rows, cross-validated on the dataset version's (run-wise) folds, one table.

A group is `NAME=PATTERN[,PATTERN...]`; a pattern is a "channel/field" glob (`taxels/*`,
`joints/*.position`, `imu/linear_acceleration.*`) matched against the version's rows. For
every group and pipeline, one model is fitted per fold on the rows of the group, and the
table gives the share of time steps right on the training parts (TRAIN, the mean over the
folds) and on the held-out folds (TEST, pooled over the out-of-fold predictions), as the
seed reports them; on a dataset without step targets each segment counts as one step. The
segment accuracy of the held-out folds stands beside them. With `allow_untestable`, the
segments of a class a fold's training part lacks are left unscored in that fold. Nothing is
written to the store.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.errors import TerrainlogError
from terrainlog.store import Store

__all__ = [
    "AblationCell",
    "AblationError",
    "AblationTable",
    "SensorGroup",
    "group_rows",
    "parse_group",
    "run_ablation",
]

I64 = npt.NDArray[np.int64]


class AblationError(TerrainlogError):
    """An ablation request cannot run: names the group, pattern or pipeline at fault."""


@dataclass(frozen=True)
class SensorGroup:
    name: str
    patterns: tuple[str, ...]


def parse_group(text: str) -> SensorGroup:
    """`NAME=PATTERN[,PATTERN...]`."""
    name, sep, rest = text.partition("=")
    patterns = tuple(p.strip() for p in rest.split(",") if p.strip())
    if not sep or not name.strip() or not patterns:
        raise AblationError(f"--group {text!r}: expected NAME=PATTERN[,PATTERN...]")
    return SensorGroup(name.strip(), patterns)


def group_rows(channel_names: Sequence[str], group: SensorGroup) -> list[int]:
    """The rows of X the group's patterns match, in X's order; every pattern must match."""
    rows: set[int] = set()
    for pattern in group.patterns:
        hits = [i for i, name in enumerate(channel_names) if fnmatch.fnmatchcase(name, pattern)]
        if not hits:
            shown = ", ".join(channel_names[:12]) + (" ..." if len(channel_names) > 12 else "")
            raise AblationError(
                f"group {group.name}: pattern {pattern!r} matches none of the dataset's rows "
                f"({shown})"
            )
        rows.update(hits)
    return sorted(rows)


@dataclass
class AblationCell:
    group: str
    pipeline: str
    rows: int
    train_step_accuracy: float
    test_step_accuracy: float
    test_segment_accuracy: float
    fit_seconds: float

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class AblationTable:
    dataset: str
    split: str
    groups: list[SensorGroup]
    pipelines: list[str]
    cells: list[AblationCell] = field(default_factory=list)

    def cell(self, group: str, pipeline: str) -> AblationCell:
        return next(c for c in self.cells if c.group == group and c.pipeline == pipeline)

    def as_json(self) -> dict[str, Any]:
        return {
            "dataset": self.dataset,
            "split": self.split,
            "groups": [{"name": g.name, "patterns": list(g.patterns)} for g in self.groups],
            "pipelines": self.pipelines,
            "cells": [c.as_json() for c in self.cells],
        }

    def text(self) -> str:
        """The seed's layout: a row per group, TRAIN then TEST step accuracy per pipeline
        (in percent), then the held-out segment accuracy."""
        from terrainlog.text import format_rows

        head = ["group", "rows"]
        head += [f"train {p}" for p in self.pipelines] + [f"test {p}" for p in self.pipelines]
        head += [f"segments {p}" for p in self.pipelines]
        rows = [head]
        for group in self.groups:
            cells = [self.cell(group.name, p) for p in self.pipelines]
            row = [group.name, str(cells[0].rows)]
            row += [f"{100 * c.train_step_accuracy:.2f}" for c in cells]
            row += [f"{100 * c.test_step_accuracy:.2f}" for c in cells]
            row += [f"{100 * c.test_segment_accuracy:.2f}" for c in cells]
            rows.append(row)
        lines = [f"dataset {self.dataset} ({self.split})", *format_rows(rows, right=True)]
        lines.append(
            "train/test: % of labelled time steps right on the training parts (mean over "
            "folds) and on the held-out folds; segments: % of held-out segments right"
        )
        return "\n".join(lines)


def run_ablation(
    store: Store,
    dataset_ref: str,
    pipelines: Sequence[str],
    groups: Sequence[SensorGroup],
    *,
    params: Mapping[str, Mapping[str, str]] | None = None,
    seed: int = 0,
    allow_untestable: bool = False,
    progress: Callable[[str], None] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> AblationTable:
    """Every pipeline on every group's rows of `dataset_ref`, cross-validated on its folds;
    `on_step` is told (cells done, cells in all) as each group and pipeline is scored."""
    from terrainlog.datasets import load_dataset
    from terrainlog.jobs.train import _folds_text, _whole_segments, check_trainable

    def say(text: str) -> None:
        if progress:
            progress(text)

    if not pipelines or not groups:
        raise AblationError("an ablation needs at least one pipeline and one --group")
    names = [g.name for g in groups]
    if len(set(names)) < len(names):
        raise AblationError(f"group names repeat: {', '.join(names)}")
    dataset = load_dataset(store, dataset_ref)
    picked = {g.name: group_rows(dataset.channel_names, g) for g in groups}
    keep = _whole_segments(dataset, say)
    for pipeline in pipelines:
        check_trainable(dataset, pipeline, allow_untestable=allow_untestable, keep=keep)
    table = AblationTable(dataset.ref, _folds_text(dataset), list(groups), list(pipelines))
    for group in groups:
        rows = picked[group.name]
        view = dataclasses.replace(
            dataset,
            X=dataset.X[:, rows],
            channel_names=tuple(dataset.channel_names[i] for i in rows),
        )
        for pipeline in pipelines:
            say(f"{group.name}: {pipeline}")
            settings = dict((params or {}).get(pipeline, {}))
            table.cells.append(
                _cell(view, keep, group=group.name, pipeline=pipeline, params=settings, seed=seed)
            )
            if on_step:
                on_step(len(table.cells), len(groups) * len(pipelines))
    return table


def _cell(
    dataset: Any, keep: I64, *, group: str, pipeline: str, params: dict[str, str], seed: int
) -> AblationCell:
    from terrainlog.jobs.train import _fit, _per_log, _settings, predict_steps
    from terrainlog.models.registry import make_pipeline

    settings = _settings(pipeline, params, seed, dataset, lambda _text: None)
    X, y = _per_log(dataset, keep, settings), dataset.y[keep]  # --param per_log as in train
    groups, folds = dataset.groups[keep], dataset.folds[keep]
    steps = (
        np.repeat(y[:, None], X.shape[2], axis=1)
        if dataset.step_y is None
        else np.asarray(dataset.step_y[keep], np.int64)
    )
    test_true, test_pred, segment_right, train_acc, seconds = [], [], [], [], 0.0
    for fold in sorted(set(folds.tolist())):
        train, test = folds != fold, folds == fold
        try:
            model = make_pipeline(pipeline, dataset.channel_names, **settings)
        except ValueError as exc:
            raise AblationError(f"{pipeline} on group {group}: {exc}") from exc
        started = time.perf_counter()
        _fit(model, X[train], y[train], groups[train], steps[train])
        seconds += time.perf_counter() - started
        segment = np.asarray(model.predict(X[test]), np.int64)
        seen = np.isin(y[test], y[train])  # untestable classes are predicted, not scored
        segment_right.append((segment == y[test])[seen])
        test_true.append(steps[test][seen])
        test_pred.append(predict_steps(model, X[test], segment)[seen])
        fitted = predict_steps(model, X[train], np.asarray(model.predict(X[train]), np.int64))
        labelled = steps[train] >= 0
        train_acc.append(float(np.mean(fitted[labelled] == steps[train][labelled])))
    true, predicted = np.concatenate(test_true), np.concatenate(test_pred)
    labelled = true >= 0
    return AblationCell(
        group=group,
        pipeline=pipeline,
        rows=len(dataset.channel_names),
        train_step_accuracy=float(np.mean(train_acc)),
        test_step_accuracy=float(np.mean(predicted[labelled] == true[labelled])),
        test_segment_accuracy=float(np.mean(np.concatenate(segment_right))),
        fit_seconds=seconds,
    )
