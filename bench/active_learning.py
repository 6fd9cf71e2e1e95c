"""The active-learning loop on BorealTC: how many labels each of the UI's orders needs.

A simulated labeller labels the BorealTC windows in rounds of `--batch` segments, taking the
next unlabelled segments in one order of the labelling UI's queue, and gives each the label
the source gave it (the oracle). After each round the pipeline is retrained on the labels
given so far and scored on held-out runs. Printed and plotted: held-out accuracy against
labels given, per order, and the headline figures (the accuracy with every pool label, the
labels each order needs to reach 95% of it, least-confident over random).

What is real here:

* the store: the BorealTC CSVs ingested with `husky-borealtc`, a dataset version of
  2.56 s windows (`create_dataset`, `--channels`, run-wise `--folds`), loaded with
  `load_dataset`; the version's fold `--test-fold` is the held-out part (whole runs, never
  labelled, never looked at for a choice), the other folds' windows are the pool;
* the orders: the UI's `SegmentQueue` (terrainlog/label_ui/queue.py) of the pool's
  segments, `ordered(QueueFilter(order=..., state="unlabelled"))`, the labeller's work view.
  After each retrain the model's predictions for every pool segment become label events of
  origin `model:<round>` with the confidence `SegmentClassifier.predict_confidence` gives,
  built as `terrainlog predict` builds them (`LabelEvent`, `event_rows`, the labels table's
  schema), and the labeller's labels human events; the queue folds both in with its own
  `LabelFold`, as it folds a poll of the store. The training labels are read back from the
  queue (its `latest` labels). The pool's source labels are hidden from the queue: they are
  the oracle, not labels the labeller starts with. "random" is not a UI order: it is the
  baseline, a seeded shuffle of the unlabelled segments;
* the model: a registered pipeline (`--pipeline`, `make_pipeline`). To keep the loop fast on
  2 cores, its feature steps (all but the last step of its scikit-learn Pipeline; for
  minirocket the MiniRocket transform and the scaling) are fitted once, without labels, on
  the pool's windows and transform the pool and the held-out runs once; each round refits
  only the last step (the head: minirocket's ridge) on the labelled windows. The
  confidences are the head's, as the pipeline computes them (`predict_confidence`: the
  probability, or the softmax of the decision function); `tests/bench/` checks that they
  equal the fitted pipeline's own. A pipeline whose feature steps need labels is refused.

Every order starts from the same seeded random first batch (so the first point is shared);
`--seeds` seeds give each order that many runs; the curves are their means. Nothing is
asserted; the figures go to bench/out/active_learning.{json,csv,png}.

    python bench/active_learning.py [--rounds 40] [--batch 25] [--seeds 5]
        [--pipeline minirocket] [--param KEY=VALUE] [--channels imu,wheels] [--quick]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib.util
import itertools
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from _common import DEFAULT_BOREALTC, OUT, REPO, machine, print_table, run_ingest

RANDOM = "random"
# the queue's own orders
UI_ORDERS = ("least confident", "least confident, log by log", "disagrees with model")
ORDER_NAMES = (*UI_ORDERS, RANDOM)
# Asked beside least confident every round; where it chooses the same segments in every
# round its session is least confident's, and is not run again.
SHADOW = "disagrees with model"
TARGET_SHARE = 0.95  # of the all-labels accuracy
STRICTER_SHARES = (0.95, 0.98, 1.0)  # printed beside it
AUTHOR = "active-learning bench"
DATASET = "bench-active-learning"


class BenchError(SystemExit):
    """A one-line reason this bench cannot run (exit 1)."""

    def __init__(self, message: str) -> None:
        super().__init__(f"active_learning: error: {message}")


@dataclasses.dataclass
class Split:
    """The loaded version split run-wise: the pool and the held-out runs."""

    ref: str
    channel_names: tuple[str, ...]
    classes: tuple[str, ...]
    rate_hz: float | None
    pool_ids: list[str]
    pool_x: npt.NDArray[np.float64]
    pool_y: npt.NDArray[np.int64]  # the oracle: the source labels, as class codes
    test_x: npt.NDArray[np.float64]
    test_y: npt.NDArray[np.int64]
    test_runs: list[str]
    pool_runs: list[str]
    left_out_invalid: int
    pool_groups: npt.NDArray[np.str_]  # each pool window's run (log id)


class HeadRefit:
    """A pipeline's feature steps fitted once on the pool, its last step refitted per round.

    `fit(rows, codes)` gives a fitted head; `predict_confidence(head, present, F)` the class
    codes and confidences the pipeline's own `predict_confidence` gives for features F;
    `as_pipeline(head, present)` the fitted `SegmentClassifier` those come from (for tests).
    """

    def __init__(
        self, name: str, channel_names: Sequence[str], params: dict[str, Any], X_pool: Any, y: Any
    ) -> None:
        from sklearn.base import clone  # type: ignore[import-untyped,unused-ignore]
        from sklearn.pipeline import Pipeline  # type: ignore[import-untyped,unused-ignore]

        from terrainlog.features.segments import as_segments
        from terrainlog.models.base import SegmentClassifier
        from terrainlog.models.registry import make_pipeline

        self.name = name
        self.estimator = make_pipeline(name, channel_names, **params)
        # The pipeline's structure: fitted on a few windows of each class (cheap), then the
        # feature steps are cloned unfitted and fitted on the whole pool without labels.
        few = np.concatenate([np.flatnonzero(y == c)[:3] for c in np.unique(y)])
        self.estimator.fit(X_pool[few], y[few])
        # A pipeline that standardises its input rows (mean and spread over the training
        # windows, no labels) gets those statistics from the whole pool, as a fit on it would.
        fit_rows = getattr(self.estimator, "_fit_standardiser", None)
        if fit_rows is not None:
            fit_rows(as_segments(X_pool, len(self.estimator.channel_names), name))
        model = self.estimator.model_
        if not isinstance(model, Pipeline) or len(model.steps) < 2:
            raise BenchError(
                f"pipeline {name}: its model is a {type(model).__name__}, not a scikit-learn "
                "Pipeline of feature steps and a head, so its head cannot be refitted alone; "
                "use minirocket, alof-adaboost or sherpatt-svm"
            )
        if type(self.estimator)._decision is not SegmentClassifier._decision:
            raise BenchError(
                f"pipeline {name}: it scores with its own decision function, which the "
                "head-only refit would not reproduce; use minirocket or alof-adaboost"
            )
        self.features = clone(model[:-1])
        self.head_template = clone(model[-1])
        self.method = self.estimator.confidence_method()
        self.step_names = [step for step, _ in model.steps]
        try:
            self.pool_F = np.asarray(self.features.fit_transform(self._segments(X_pool)))
        except (TypeError, ValueError) as exc:
            raise BenchError(
                f"pipeline {name}: its feature steps {self.step_names[:-1]} do not fit "
                f"without labels ({exc}); use minirocket or alof-adaboost"
            ) from None

    def _segments(self, X: Any) -> npt.NDArray[np.float64]:
        """X as the pipeline's `fit` prepares it (float64, short segments edge-padded)."""
        from terrainlog.features.segments import as_segments

        segments = as_segments(X, len(self.estimator.channel_names), self.name)
        standardised = getattr(self.estimator, "_standardised", None)
        if standardised is not None:  # the pool's row statistics, as the pipeline applies them
            segments = standardised(segments)
        prepared: npt.NDArray[np.float64] = self.estimator._prepare(segments)  # as fit does
        return prepared

    def transform(self, X: Any) -> npt.NDArray[np.float64]:
        return np.asarray(self.features.transform(self._segments(X)))

    def fit(self, F: Any, codes: npt.NDArray[np.int64]) -> tuple[Any, npt.NDArray[np.int64]]:
        """The head fitted on features F and class codes; and the codes it knows (sorted),
        as the pipeline's `classes_` would be for these labels."""
        from sklearn.base import clone

        present = np.unique(codes)
        head = clone(self.head_template)
        head.fit(F, np.searchsorted(present, codes))
        return head, present

    def predict_confidence(
        self, head: Any, present: npt.NDArray[np.int64], F: Any
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Class codes and confidences for features F, as `SegmentClassifier.
        predict_confidence` computes them (its `_codes_and_scores` on a Pipeline)."""
        local, scores = self._scores(head, present, F)
        return present[local], scores[np.arange(len(local)), local]

    def log_scores(
        self, head: Any, present: npt.NDArray[np.int64], F: Any, n_classes: int
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Class codes and log class scores over all `n_classes` (-inf for a class the head
        never saw), as `terrainlog.models.calibration.class_scores` gives them."""
        local, scores = self._scores(head, present, F)
        out = np.full((len(local), n_classes), -np.inf)
        out[:, present] = np.log(np.clip(scores, 1e-300, None))
        return present[local], out

    def _scores(
        self, head: Any, present: npt.NDArray[np.int64], F: Any
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64]]:
        from terrainlog.models.base import softmax_scores

        local = np.asarray(head.predict(F), dtype=np.intp)
        if self.method == "probability":
            scores = np.asarray(head.predict_proba(F), dtype=np.float64)
        else:
            scores = softmax_scores(head.decision_function(F), len(present))
        return local, scores

    def calibrator(
        self, method: str, F: Any, codes: Any, runs: Any, *, n_classes: int, folds: int = 3
    ) -> Any:
        """A `Calibrator` fitted on out-of-fold log scores of the labelled windows F (run-wise
        folds, at most `folds`), as a run trained with `--calibrate` fits one on scores of
        segments its models did not see; None where fewer than two runs are labelled or no
        fold's training part has two classes."""
        from sklearn.model_selection import GroupKFold

        from terrainlog.models.calibration import Calibrator

        k = min(folds, len(set(runs.tolist())))
        if k < 2:
            return None
        scores, truth = [], []
        for inside, outside in GroupKFold(n_splits=k).split(F, codes, runs):
            if len(set(codes[inside].tolist())) < 2:
                continue
            head, present = self.fit(F[inside], codes[inside])
            scores.append(self.log_scores(head, present, F[outside], n_classes)[1])
            truth.append(codes[outside])
        if not scores:
            return None
        try:
            return Calibrator(method).fit(np.concatenate(scores), np.concatenate(truth))
        except ValueError:
            return None

    def as_pipeline(self, head: Any, present: npt.NDArray[np.int64], classes: Sequence[str]) -> Any:
        """The fitted pipeline of this round: its own class, the pool-fitted feature steps and
        `head`, with classes_ the labels of `present` (class codes of `classes`)."""
        from sklearn.base import clone
        from sklearn.pipeline import Pipeline

        estimator = clone(self.estimator)
        estimator.model_ = Pipeline([*self.features.steps, (self.step_names[-1], head)])
        estimator.classes_ = np.asarray(classes, dtype=object)[present]
        estimator.n_features_in_ = self.estimator.n_features_in_
        estimator.n_timepoints_ = self.estimator.n_timepoints_
        for name in ("row_mean_", "row_scale_"):  # the input rows' standardisation, if any
            if hasattr(self.estimator, name):
                setattr(estimator, name, getattr(self.estimator, name))
        return estimator


def build_store(source: Path, root: Path) -> None:
    if not source.is_dir():
        raise BenchError(f"{source}: no BorealTC folder there (give --borealtc PATH)")
    done = run_ingest([source], "husky-borealtc", root, jobs=1)
    if done["failed"]:
        raise BenchError(
            f"{source}: {len(done['failed'])} runs failed to ingest: {done['failed'][0]}"
        )
    print(f"ingested {done['registered']} runs of {source} in {done['seconds']:.1f} s", flush=True)


def load_split(store: Any, channels: tuple[str, ...], folds: int, test_fold: int) -> Split:
    from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset

    spec = DatasetSpec(
        kind="window",
        filters=("channels has imu",),
        split_by="run",
        folds=folds,
        channels=channels,
    )
    created = create_dataset(store, DATASET, spec)
    ds = load_dataset(store, created.version.ref)
    whole = ds.valid.all(axis=1)  # as train: segments with invalid samples are left out
    if test_fold not in set(ds.folds.tolist()):
        raise BenchError(f"{ds.ref}: no fold {test_fold}; it has {sorted(set(ds.folds.tolist()))}")
    test = whole & (ds.folds == test_fold)
    pool = whole & (ds.folds != test_fold)
    names = dict(
        zip(
            ds.segments.column("group").to_pylist(),
            ds.segments.column("log_name").to_pylist(),
            strict=True,
        )
    )
    ids = np.asarray(ds.segments.column("segment_id").to_pylist(), dtype=object)
    missing = sorted(set(ds.y[test].tolist()) - set(ds.y[pool].tolist()))
    if missing:
        raise BenchError(
            f"{ds.ref}: the held-out fold {test_fold} has classes the pool lacks "
            f"({', '.join(ds.classes[c] for c in missing)}); give another --test-fold"
        )
    return Split(
        ref=ds.ref,
        channel_names=ds.channel_names,
        classes=ds.classes,
        rate_hz=ds.rate_hz,
        pool_ids=[str(s) for s in ids[pool]],
        pool_x=ds.X[pool],
        pool_y=ds.y[pool],
        test_x=ds.X[test],
        test_y=ds.y[test],
        test_runs=sorted({names[g] for g in ds.groups[test].tolist()}),
        pool_runs=sorted({names[g] for g in ds.groups[pool].tolist()}),
        left_out_invalid=int((~whole).sum()),
        pool_groups=ds.groups[pool],
    )


def pipeline_settings(
    name: str, given: dict[str, str], rate_hz: float | None, quick: bool
) -> dict[str, Any]:
    """The pipeline's parameters: `--param`, a sample rate as train fills it, two jobs where
    it has them, and fewer kernels for a quick minirocket."""
    from terrainlog.models.registry import RATE_PARAM, pipeline_params

    known = pipeline_params(name)
    settings: dict[str, Any] = dict(given)
    if RATE_PARAM in known and RATE_PARAM not in settings and rate_hz:
        settings[RATE_PARAM] = float(rate_hz)
    if "n_jobs" in known and "n_jobs" not in settings:
        settings["n_jobs"] = 2
    if quick and "n_kernels" in known and "n_kernels" not in settings:
        settings["n_kernels"] = 840
    return settings


def base_queue(store: Any, pool_ids: list[str]) -> Any:
    """The UI queue's table of the pool's segments, their source labels hidden (the
    oracle)."""
    import pyarrow as pa

    from terrainlog.label_ui.queue import SegmentQueue

    opened = SegmentQueue.open(store, kind="window", segment_ids=set(pool_ids))
    if len(opened) != len(pool_ids):
        raise BenchError(
            f"{store.root}: the queue has {len(opened)} of the pool's {len(pool_ids)} windows"
        )
    table = opened.table
    at = table.schema.get_field_index("source_label")
    hidden = pa.nulls(table.num_rows, table.schema.field(at).type)
    return table.set_column(at, table.schema.field(at), hidden)


def events_table(events: Sequence[Any]) -> Any:
    """Label events as rows of the labels table, as `append_events` commits them."""
    import pyarrow as pa

    from terrainlog.labels.events import event_rows
    from terrainlog.store.tables import LABELS_SCHEMA

    return pa.Table.from_pylist(event_rows(events), schema=LABELS_SCHEMA)


def macro_f1(truth: npt.NDArray[np.int64], guess: npt.NDArray[np.int64], n: int) -> float:
    scores = []
    for c in range(n):
        if not (truth == c).any():
            continue
        tp = float(((guess == c) & (truth == c)).sum())
        denominator = float((guess == c).sum() + (truth == c).sum())
        scores.append(2 * tp / denominator if denominator else 0.0)
    return float(np.mean(scores))


def first_batch(codes: npt.NDArray[np.int64], size: int, seed: int) -> list[int]:
    """`size` pool positions drawn with `seed`, at least two classes among them (a head needs
    two): if the draw has one, its last is swapped for the first drawn of another class."""
    order = np.random.default_rng(seed).permutation(len(codes))
    chosen = [int(i) for i in order[:size]]
    if len({int(codes[i]) for i in chosen}) < 2:
        other = next(int(i) for i in order[size:] if codes[i] != codes[chosen[0]])
        chosen[-1] = other
    return chosen


def simulate(
    *,
    order: str,
    seed: int,
    rows: Any,
    split: Split,
    refit: HeadRefit,
    test_f: npt.NDArray[np.float64],
    batch: int,
    rounds: int,
    shadow: str | None = None,
    calibrate: str = "none",
    first: int | None = None,
) -> tuple[list[dict[str, Any]], bool]:
    """One labeller's session in `order`: the curve of (labels given, held-out scores), and
    whether the queue's order `shadow`, asked on the same queue every round, would have
    chosen the same segments every time (then its session is this one)."""
    from terrainlog.label_ui.queue import LabelFold, QueueFilter, SegmentQueue
    from terrainlog.labels.events import LabelEvent

    queue = SegmentQueue(table=rows)
    fold = LabelFold()
    position = {s: i for i, s in enumerate(split.pool_ids)}
    classes = split.classes
    rng = np.random.default_rng(10_000 + seed)
    slug = order.replace(" ", "-")
    work = QueueFilter(order="by log" if order == RANDOM else order, state="unlabelled")

    def give(positions: Sequence[int]) -> None:
        human = [
            LabelEvent(split.pool_ids[i], classes[int(split.pool_y[i])], "oracle", "human")
            for i in positions
        ]
        fold.apply(queue, fold.fold(events_table(human)))

    give(first_batch(split.pool_y, first or batch, seed))
    curve: list[dict[str, Any]] = []
    same = shadow is not None
    for step in range(rounds + 1):
        labelled = sorted(position[s] for s in queue.labels)  # what the UI holds as labelled
        codes = np.asarray([classes.index(queue.labels[split.pool_ids[i]]) for i in labelled])
        head, present = refit.fit(refit.pool_F[labelled], codes)
        guess, _ = refit.predict_confidence(head, present, test_f)
        curve.append(
            {
                "labels": len(labelled),
                "accuracy": float((guess == split.test_y).mean()),
                "macro_f1": macro_f1(split.test_y, guess, len(classes)),
                "classes_seen": len(present),
            }
        )
        if step == rounds:
            break
        predicted, confidence = refit.predict_confidence(head, present, refit.pool_F)
        calibrator = None
        if calibrate != "none" and order != RANDOM:  # random's choices use no confidence
            calibrator = refit.calibrator(
                calibrate,
                refit.pool_F[labelled],
                codes,
                split.pool_groups[labelled],
                n_classes=len(classes),
            )
        if calibrator is not None:
            predicted, z = refit.log_scores(head, present, refit.pool_F, len(classes))
            confidence = calibrator.confidence(z, predicted)
        curve[-1]["calibrated"] = calibrator is not None
        origin = f"model:al-{slug}-s{seed}-r{step}"
        suggestions = [
            LabelEvent(s, classes[int(p)], AUTHOR, origin, float(c))
            for s, p, c in zip(split.pool_ids, predicted, confidence, strict=True)
        ]
        fold.apply(queue, fold.fold(events_table(suggestions)))
        waiting = queue.ordered(work)
        if not waiting:
            break
        if order == RANDOM:
            picks = rng.permutation(len(waiting))[:batch]
            chosen = [waiting[i] for i in sorted(picks)]
        else:
            chosen = waiting[:batch]
        if shadow is not None:
            same = (
                same
                and queue.ordered(QueueFilter(order=shadow, state="unlabelled"))[:batch] == chosen
            )
        give([position[s] for s in chosen])
    return curve, same


def labels_to_reach(curve: Sequence[dict[str, Any]], target: float) -> int | None:
    for point in curve:
        if point["accuracy"] >= target:
            return int(point["labels"])
    return None


def mean_curve(curves: Sequence[Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    steps = min(len(c) for c in curves)
    out = []
    for i in range(steps):
        accuracies = [c[i]["accuracy"] for c in curves]
        out.append(
            {
                "labels": round(float(np.mean([c[i]["labels"] for c in curves]))),
                "accuracy": float(np.mean(accuracies)),
                "accuracy_sd": float(np.std(accuracies)),
                "macro_f1": float(np.mean([c[i]["macro_f1"] for c in curves])),
            }
        )
    return out


def confidence_note(calibrate: str, method: str) -> str:
    own = "probability" if method == "probability" else "softmax of the decision function"
    if calibrate != "none":
        return (
            f"calibrated ({calibrate}, terrainlog.models.calibration) each round on run-wise "
            f"out-of-fold scores of the labelled windows, where two runs are labelled; the "
            f"pipeline's own {own} before that"
        )
    if importlib.util.find_spec("terrainlog.models.calibration") is None:
        return f"uncalibrated: the pipeline's own {own} (no terrainlog.models.calibration here)"
    return f"uncalibrated: the pipeline's own {own} (give --calibrate temperature to calibrate)"


def write_plot_png(path: Path, result: dict[str, Any]) -> None:
    """Accuracy against labels given, one line per order, with Pillow (no matplotlib in the
    project's environment)."""
    from PIL import Image, ImageDraw

    width, height, left, right, top, bottom = 960, 600, 80, 220, 50, 70
    image = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(image)
    curves = {o: r["mean_curve"] for o, r in result["orders"].items()}
    xs = [p["labels"] for c in curves.values() for p in c]
    ys = [p["accuracy"] for c in curves.values() for p in c] + [result["all_labels"]["accuracy"]]
    x0, x1 = 0.0, float(max(xs))
    y0, y1 = max(0.0, min(ys) - 0.05), min(1.0, max(ys) + 0.03)

    def at(x: float, y: float) -> tuple[float, float]:
        px = left + (x - x0) / (x1 - x0 or 1.0) * (width - left - right)
        py = height - bottom - (y - y0) / (y1 - y0 or 1.0) * (height - top - bottom)
        return px, py

    draw.rectangle([left, top, width - right, height - bottom], outline="black")
    for k in range(6):
        x = x0 + (x1 - x0) * k / 5
        y = y0 + (y1 - y0) * k / 5
        px, _ = at(x, y0)
        _, py = at(x0, y)
        draw.line([px, height - bottom, px, height - bottom + 5], fill="black")
        draw.text((px - 12, height - bottom + 8), f"{x:.0f}", fill="black")
        draw.line([left - 5, py, left, py], fill="black")
        draw.text((left - 45, py - 6), f"{y:.3f}", fill="black")
    draw.text((width / 2 - 60, height - 30), "labels given", fill="black")
    draw.text((left, 15), result["title"], fill="black")
    colours = {
        "least confident": "#1f77b4",
        "least confident, log by log": "#9467bd",
        "disagrees with model": "#2ca02c",
        RANDOM: "#d62728",
    }
    for name, level in (
        ("all labels", result["all_labels"]["accuracy"]),
        ("95%", result["target"]),
    ):
        _, py = at(x0, level)
        for px in range(left, width - right, 12):
            draw.line([px, py, min(px + 6, width - right), py], fill="gray")
        draw.text((left + 6, py - 14), f"{name} {level:.3f}", fill="gray")
    for k, (order, curve) in enumerate(curves.items()):
        points = [at(p["labels"], p["accuracy"]) for p in curve]
        colour = colours.get(order, "black")
        thick = 5 if order == "least confident" else 2  # disagrees may lie on its line
        for (ax, ay), (bx, by) in itertools.pairwise(points):
            draw.line([ax, ay, bx, by], fill=colour, width=thick)
        for px, py in points:
            draw.ellipse([px - 2, py - 2, px + 2, py + 2], outline=colour)
        draw.line(
            [width - right + 5, top + 20 * k + 40, width - right + 30, top + 20 * k + 40],
            fill=colour,
            width=thick,
        )
        draw.text((width - right + 35, top + 20 * k + 34), order, fill="black")
    image.save(path)


def write_csv(path: Path, result: dict[str, Any]) -> None:
    with path.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["order", "seed", "round", "labels", "accuracy", "macro_f1"])
        for order, runs in result["orders"].items():
            for run in runs["seeds"]:
                for step, point in enumerate(run["curve"]):
                    out.writerow(
                        [
                            order,
                            run["seed"],
                            step,
                            point["labels"],
                            f"{point['accuracy']:.6f}",
                            f"{point['macro_f1']:.6f}",
                        ]
                    )


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--pipeline", default="minirocket")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--channels", default="imu,wheels")
    parser.add_argument("--folds", type=int, default=5, help="run-wise folds of the version")
    parser.add_argument("--test-fold", type=int, default=0, help="the held-out fold")
    parser.add_argument("--rounds", type=int, help="rounds after the first batch (default 40)")
    parser.add_argument("--batch", type=int, help="segments labelled per round (default 25)")
    parser.add_argument("--seeds", type=int, help="runs per order (default 5)")
    parser.add_argument(
        "--first", type=int, help="labels of the seeded random first batch (default --batch)"
    )
    parser.add_argument("--quick", action="store_true", help="4 rounds of 20, 2 seeds")
    parser.add_argument(
        "--calibrate",
        choices=("none", "temperature", "isotonic"),
        default="none",
        help="calibrate the confidences each round on run-wise out-of-fold scores of the "
        "labelled windows (terrainlog.models.calibration), as train --calibrate; default none",
    )
    parser.add_argument("--out", type=Path, default=OUT, help="folder of the results")
    parser.add_argument("--tmp", type=Path, help="folder for the scratch store")
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    defaults = (4, 20, 2) if args.quick else (40, 25, 5)
    args.rounds = defaults[0] if args.rounds is None else args.rounds
    args.batch = defaults[1] if args.batch is None else args.batch
    args.seeds = defaults[2] if args.seeds is None else args.seeds
    if args.rounds < 1 or args.batch < 2 or args.seeds < 1 or (args.first or 2) < 2:
        parser.error("--rounds and --seeds must be at least 1, --batch and --first at least 2")
    for item in args.param:
        if "=" not in item:
            parser.error(f"--param {item}: expected KEY=VALUE")
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    from terrainlog.errors import TerrainlogError
    from terrainlog.store import Store

    args = parse_args(argv)
    started = time.perf_counter()
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="terrainlog-albench-", dir=args.tmp) as scratch:
        root = args.store or Path(scratch) / "store"
        try:
            if args.store is None:
                build_store(args.borealtc, root)
            store = Store.open(root)
            split = load_split(store, tuple(args.channels.split(",")), args.folds, args.test_fold)
            given = dict(item.split("=", 1) for item in args.param)
            settings = pipeline_settings(args.pipeline, given, split.rate_hz, args.quick)
            t0 = time.perf_counter()
            refit = HeadRefit(
                args.pipeline, split.channel_names, settings, split.pool_x, split.pool_y
            )
            test_f = refit.transform(split.test_x)
            transform_s = time.perf_counter() - t0
            rows = base_queue(store, split.pool_ids)
        except TerrainlogError as exc:
            raise BenchError(str(exc).splitlines()[0]) from None
        print(
            f"{split.ref}: pool {len(split.pool_ids)} windows of {len(split.pool_runs)} runs, "
            f"held out {len(split.test_y)} windows of {len(split.test_runs)} runs (fold "
            f"{args.test_fold}); {split.left_out_invalid} windows with invalid samples left out",
            flush=True,
        )
        print(
            f"{args.pipeline} {settings}: feature steps {refit.step_names[:-1]} fitted once on the "
            f"pool's windows without labels ({transform_s:.1f} s with the transforms), the head "
            f"({refit.step_names[-1]}) refitted each round; confidences: "
            + confidence_note(args.calibrate, refit.method),
            flush=True,
        )
        head, present = refit.fit(refit.pool_F, split.pool_y)
        guess, _ = refit.predict_confidence(head, present, test_f)
        all_labels = {
            "labels": len(split.pool_y),
            "accuracy": float((guess == split.test_y).mean()),
            "macro_f1": macro_f1(split.test_y, guess, len(split.classes)),
        }
        if not args.quick:  # the pipeline's own fit on every pool label, as a cross-check
            from terrainlog.models.registry import make_pipeline

            t0 = time.perf_counter()
            whole = make_pipeline(args.pipeline, split.channel_names, **settings)
            whole.fit(split.pool_x, np.asarray(split.classes)[split.pool_y])
            own = whole.predict(split.test_x) == np.asarray(split.classes)[split.test_y]
            all_labels["pipeline_fit_accuracy"] = float(own.mean())
            all_labels["pipeline_fit_seconds"] = time.perf_counter() - t0
        target = TARGET_SHARE * all_labels["accuracy"]
        own_fit = all_labels.get("pipeline_fit_accuracy")
        print(
            f"all {all_labels['labels']} pool labels: held-out accuracy "
            f"{all_labels['accuracy']:.3f}"
            + ("" if own_fit is None else f" (the pipeline's own fit: {own_fit:.3f})")
            + f"; 95% of it: {target:.3f}",
            flush=True,
        )
        orders: dict[str, Any] = {}
        shadowed: dict[int, list[dict[str, Any]]] = {}  # seed: least confident's curve
        for order in ORDER_NAMES:
            runs = []
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                reused = order == SHADOW and seed in shadowed
                if reused:
                    curve = [dict(point) for point in shadowed[seed]]
                else:
                    curve, same = simulate(
                        order=order,
                        seed=seed,
                        rows=rows,
                        split=split,
                        refit=refit,
                        test_f=test_f,
                        batch=args.batch,
                        rounds=args.rounds,
                        shadow=SHADOW if order == "least confident" else None,
                        calibrate=args.calibrate,
                        first=args.first,
                    )
                    if same:
                        shadowed[seed] = curve
                reach = labels_to_reach(curve, target)
                runs.append(
                    {
                        "seed": seed,
                        "curve": curve,
                        "labels_to_target": reach,
                        "seconds": time.perf_counter() - t0,
                        "same_choices_as_least_confident": reused,
                    }
                )
                print(
                    f"{order} seed {seed}: {curve[-1]['labels']} labels -> "
                    f"{curve[-1]['accuracy']:.3f}; "
                    f"95% reached at {reach if reach is not None else 'never'} "
                    f"({time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )
            mean = mean_curve([r["curve"] for r in runs])
            orders[order] = {
                "seeds": runs,
                "mean_curve": mean,
                "labels_to_target": labels_to_reach(mean, target),
            }
    return report(
        args=args,
        split=split,
        refit=refit,
        settings=settings,
        all_labels=all_labels,
        target=target,
        orders=orders,
        started=started,
        load_start=load_start,
    )


def report(
    *,
    args: argparse.Namespace,
    split: Split,
    refit: HeadRefit,
    settings: dict[str, Any],
    all_labels: dict[str, Any],
    target: float,
    orders: dict[str, Any],
    started: float,
    load_start: tuple[float, float, float],
) -> dict[str, Any]:
    means = {o: r["mean_curve"] for o, r in orders.items()}
    steps = min(len(c) for c in means.values())
    table = [
        [means[RANDOM][i]["labels"]]
        + [means[o][i]["accuracy"] for o in ORDER_NAMES]
        + [means[RANDOM][i]["accuracy_sd"]]
        for i in range(steps)
    ]
    print_table(
        f"held-out accuracy against labels given, mean of {args.seeds} seeds ({args.pipeline}, "
        f"{len(split.test_runs)} held-out runs)",
        ["labels", *ORDER_NAMES, "random sd"],
        table,
    )
    most = max(p["labels"] for c in means.values() for p in c)
    needed = {o: r["labels_to_target"] for o, r in orders.items()}
    lc, rnd = needed["least confident"], needed[RANDOM]
    if lc is not None and rnd is not None:
        ratio, bound = lc / rnd, "="
    elif lc is not None:  # random never got there: the ratio is at most lc / most
        ratio, bound = lc / most, "<"
    else:
        ratio, bound = None, "?"
    goal = None if ratio is None else (ratio <= 0.5 if bound == "=" else ratio <= 0.5 or None)
    identical = all(r["same_choices_as_least_confident"] for r in orders[SHADOW]["seeds"])
    print(
        f"\nall {all_labels['labels']} labels: held-out accuracy "
        f"{all_labels['accuracy']:.3f}; target (95%) {target:.3f}"
    )
    for order in ORDER_NAMES:
        per_seed = [r["labels_to_target"] for r in orders[order]["seeds"]]
        shown = needed[order] if needed[order] is not None else f"> {most}"
        print(f"labels to 95%, {order}: {shown} (mean curve; per seed {per_seed})")
    if ratio is None:
        print("least confident / random: - (least confident never reached 95%)")
    else:
        print(
            f"least confident / random: {bound} {ratio:.2f} (goal <= 0.5: "
            f"{'met' if goal else 'not met' if goal is False else 'undecided'})"
        )
    spread = needed["least confident, log by log"]
    if spread is not None and rnd is not None:
        print(f"least confident, log by log / random: {spread / rnd:.2f} (goal <= 0.5)")
    stricter = {
        f"{share:.2f}": {
            o: labels_to_reach(means[o], share * all_labels["accuracy"]) for o in ORDER_NAMES
        }
        for share in STRICTER_SHARES
    }
    print_table(
        "labels each order's mean curve needs to reach a share of the all-labels accuracy "
        f"(-: not within {most})",
        ["share", *ORDER_NAMES],
        [[share, *(row[o] for o in ORDER_NAMES)] for share, row in stricter.items()],
    )
    if identical:
        print(
            "disagrees with model: the queue chose the same segments as least confident in "
            "every round of every seed (asked on the same queue each round), so its curve is "
            "least confident's: on unlabelled segments every suggestion differs from the "
            "missing label, and the queue's key falls through to the confidence"
        )
    seconds = time.perf_counter() - started
    load_end = os.getloadavg()
    print(
        f"\n{seconds:.0f} s in all; load average {load_start[0]:.2f} at the start, "
        f"{load_end[0]:.2f} at the end"
    )
    result: dict[str, Any] = {
        "title": (
            f"BorealTC active learning: {args.pipeline}, rounds of {args.batch}, {args.seeds} seeds"
        ),
        "machine": machine(),
        "command": " ".join(["python bench/active_learning.py", *args.argv]),
        "settings": {
            "pipeline": args.pipeline,
            "params": dict(settings),
            "channels": args.channels,
            "folds": args.folds,
            "test_fold": args.test_fold,
            "rounds": args.rounds,
            "batch": args.batch,
            "first": args.first or args.batch,
            "seeds": args.seeds,
            "quick": args.quick,
            "calibrate": args.calibrate,
            "queue_filter_state": "unlabelled",
        },
        "model": {
            "feature_steps": refit.step_names[:-1],
            "head": refit.step_names[-1],
            "fitted": "feature steps once on the pool without labels; the head every round",
            "confidence_method": refit.method,
            "confidence": confidence_note(args.calibrate, refit.method),
            "calibrate": args.calibrate,
        },
        "split": {
            "dataset": split.ref,
            "pool_segments": len(split.pool_ids),
            "pool_runs": len(split.pool_runs),
            "test_segments": len(split.test_y),
            "test_runs": split.test_runs,
            "left_out_invalid": split.left_out_invalid,
            "classes": list(split.classes),
        },
        "all_labels": all_labels,
        "target_share": TARGET_SHARE,
        "target": target,
        "orders": orders,
        "labels_to_target": needed,
        "labels_to_share": stricter,
        "ratio_least_confident_to_random": ratio,
        "ratio_bound": bound,
        "goal_met": goal,
        "disagrees_same_as_least_confident": identical,
        "seconds": seconds,
        "load_average": {"start": list(load_start), "end": list(load_end)},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "active_learning.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    write_csv(args.out / "active_learning.csv", result)
    write_plot_png(args.out / "active_learning.png", result)
    shown = args.out.relative_to(REPO) if args.out.is_relative_to(REPO) else args.out
    print(f"results written to {shown}/active_learning.json, .csv and .png")
    return result


if __name__ == "__main__":
    main()
