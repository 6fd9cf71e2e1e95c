"""`terrainlog predict`: a stored model labels segments as `model:<run id>` events.

A model that estimates terrain attributes (contrastive-attributes: `attributes(X)`, the
coordinates of each segment's GMM component mean in its reduced space, on [0, 1] over the
training segments) writes them into the events' `attributes`, so the labelling UI can show
them: coordinate k takes the name of the store taxonomy's k-th numeric attribute, scaled
onto that attribute's range (min + v * (max - min)); coordinates beyond the taxonomy's
attributes keep the model's own names (`attribute_k`, k from 1) on [0, 1]. The scaling is
not a calibration: which coordinate tracks a measured property, and in which direction, is
what `contrastive.attribute_metrics` measures.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from terrainlog.errors import TerrainlogError
from terrainlog.models.base import SegmentClassifier
from terrainlog.store import Store

if TYPE_CHECKING:
    from terrainlog.labels.taxonomy import Taxonomy

__all__ = ["Predicted", "estimated_attributes", "predict", "predict_segments"]


def _logs_of(
    store: Store, log_ids: list[str] | None, channels: set[str]
) -> tuple[pd.DataFrame, int]:
    """The chosen logs (default: every log that has the model's channels) and how many of
    every log were skipped for lacking them; a chosen log that lacks them is an error."""
    logs = store.logs_table().to_pandas()[["log_id", "name", "object_sha256", "channels"]]
    has = logs.channels.map(lambda have: channels <= set(have))
    if not log_ids:
        return logs[has], int((~has).sum())
    chosen = logs.log_id.map(lambda i: any(i.startswith(p) for p in log_ids))
    unknown = [p for p in log_ids if not logs.log_id.str.startswith(p).any()]
    if unknown:
        raise TerrainlogError(f"{store.root}: no log with id {unknown[0]!r}")
    lacking = logs[chosen & ~has]
    if len(lacking):
        row = lacking.iloc[0]
        raise TerrainlogError(
            f"log {row['name']} ({row['log_id']}) lacks the model's channels "
            f"{', '.join(sorted(channels - set(row['channels'])))}"
        )
    return logs[chosen], 0


def _segments_of(
    store: Store, kind: str, params: str | None, logs: pd.DataFrame, segment_ids: set[str] | None
) -> pd.DataFrame:
    segments = store.segments_table().to_pandas()
    segments = segments[segments.kind == kind]
    if params is not None:
        segments = segments[segments.params == params]
    if segment_ids is not None:
        segments = segments[segments.segment_id.isin(segment_ids)]
    frame = segments.merge(
        logs.drop(columns="channels").rename(columns={"name": "log_name"}), on="log_id"
    )
    ordered: pd.DataFrame = frame.sort_values(["log_id", "start_index"]).reset_index(drop=True)
    return ordered


@dataclass(frozen=True)
class Predicted:
    """What `predict` did: events appended, and segments it could not label."""

    labelled: int
    left_out_invalid: int  # segments with invalid samples, as train leaves them out
    left_out_logs: int = 0  # logs without the model's channels (when no logs were named)
    left_out_long: int = 0  # longer than the padded version the model was trained on


def _run_of(store: Store, run_id: str) -> dict[str, Any]:
    runs = store.runs.read().to_pylist() if store.runs.exists() else []
    hits = [r for r in runs if r["run_id"].startswith(run_id)]
    if len(hits) != 1:
        raise TerrainlogError(f"{store.root}: {len(hits)} runs match {run_id!r}")
    run: dict[str, Any] = hits[0]
    return run


def _model_of(store: Store, run: dict[str, Any]) -> SegmentClassifier:
    """The run's fitted pipeline, checked to be one whose classes are the run's."""
    from terrainlog.models.persist import ModelFileError, load_model

    path = store.object_path(run["model_sha256"], f"the model of run {run['run_id']}")
    model = load_model(path, run["model_sha256"])
    codes = getattr(model, "classes_", None)
    if not isinstance(model, SegmentClassifier) or codes is None:
        raise ModelFileError(
            f"{path}: holds a {type(model).__name__}, not a fitted terrainlog pipeline "
            f"(run {run['run_id']})"
        )
    if not all(0 <= int(c) < len(run["classes"]) for c in codes):
        raise ModelFileError(
            f"{path}: its classes {list(codes)} are not codes of run {run['run_id']}'s "
            f"{len(run['classes'])} classes"
        )
    return model


def predict(
    store: Store,
    run_id: str,
    log_ids: list[str] | None = None,
    author: str = "terrainlog predict",
    *,
    progress: Callable[[str], None] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> int:
    """`predict_segments`, returning the number of segments labelled; the segments left out
    for invalid samples or their length and the logs left out for lacking channels are told
    to `progress`."""
    done = predict_segments(store, run_id, log_ids, author, on_step=on_step)
    if done.left_out_invalid and progress:
        progress(f"{done.left_out_invalid} segments with invalid samples left out")
    if done.left_out_logs and progress:
        progress(f"{done.left_out_logs} logs without the model's channels left out")
    if done.left_out_long and progress:
        progress(f"{done.left_out_long} segments longer than the run's padded length left out")
    return done.labelled


def predict_segments(
    store: Store,
    run_id: str,
    log_ids: list[str] | None = None,
    author: str = "terrainlog predict",
    *,
    segment_ids: set[str] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> Predicted:
    """Label every segment of the run's kind in `log_ids` (default: every log with the
    model's channels), or only those of `segment_ids`.

    The model is loaded from its object after checking its sha256; its predictions go into the
    labels table as events of origin `model:<run id>` with the model's confidence in [0, 1]
    (see `SegmentClassifier.predict_confidence`), which the labelling UI can show as
    suggestions and sort by; a run trained with `--calibrate` gives the calibrated
    probability of the predicted class instead (its recorded calibrator). Segments with
    invalid samples are left out, as train leaves them out, and counted. `on_step` is told
    (phases done, 4) as the segments are chosen, read, predicted and appended.
    """
    step = on_step or (lambda _done, _total: None)
    from terrainlog.datasets import load_index
    from terrainlog.datasets.arrays import Layout
    from terrainlog.labels.events import LabelEvent, append_events
    from terrainlog.labels.taxonomy import ensure_taxonomy

    run = _run_of(store, run_id)
    info, index = load_index(store, run["dataset"])
    params = index.frame["params"].iloc[0] if "params" in index.frame.columns else None
    channels = {name.split("/", 1)[0] for name in info.channel_names}
    logs, skipped = _logs_of(store, log_ids, channels)
    frame = _segments_of(store, info.spec.kind, params, logs, segment_ids)
    step(1, 4)
    if frame.empty:
        return Predicted(0, 0, skipped)
    model = _model_of(store, run)
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    frame, too_long = _fitting(frame, info)
    X, valid = _arrays(store, frame, layout, info.resample)
    whole = np.flatnonzero(valid.all(axis=1))
    step(2, 4)
    if len(whole) == 0:
        return Predicted(0, len(frame), skipped, too_long)
    classes = run["classes"]
    X_whole = _per_log(run, model, X[whole], frame["log_id"].iloc[whole].to_numpy())
    predicted, confidence, calibrated = _confidences(run, model, X_whole, len(classes))
    step(3, 4)
    taxonomy = ensure_taxonomy(store)
    attributes, taxonomy = estimated_attributes(model, X_whole, taxonomy)
    about = {"dataset": run["dataset"], "pipeline": run["pipeline"]}
    if calibrated:
        about["confidence"] = f"calibrated ({calibrated}, fitted on the run's out-of-fold scores)"
    if any(attributes):
        about["attributes"] = "the GMM component mean of the segment, reduced coordinates"
    note = json.dumps(about)
    events = [
        LabelEvent(
            segment_id=str(seg),
            label=classes[int(p)],
            author=author,
            origin=f"model:{run['run_id']}",
            confidence=float(c),
            note=note,
            attributes=values,
        )
        for seg, p, c, values in zip(
            frame["segment_id"].iloc[whole], predicted, confidence, attributes, strict=True
        )
    ]
    append_events(store, events, taxonomy=taxonomy, description=f"predict with run {run['run_id']}")
    step(4, 4)
    return Predicted(len(events), len(frame) - len(whole), skipped, too_long)


def _per_log(run: dict[str, Any], model: Any, X: Any, logs: Any) -> Any:
    """X with each log's rows normalised by that log's predicted segments, where the model
    was trained so (its `per_log_`, or the run's `per_log` parameter; models.per_log)."""
    from terrainlog.models.per_log import model_mode, normalise_logs, settings_mode

    mode = model_mode(model)
    if mode == "none":
        mode = settings_mode(json.loads(run.get("params") or "{}"))
    return normalise_logs(X, logs, mode)


def _confidences(run: dict[str, Any], model: Any, X: Any, n_classes: int) -> tuple[Any, Any, str]:
    """Predicted class codes, their confidences and the calibration method ('' for none):
    a run trained with --calibrate gives its final calibrator's probability of the predicted
    class, others the pipeline's own confidence."""
    from terrainlog.jobs.train import run_calibrator

    calibrator = run_calibrator(run)
    if calibrator is None:
        predicted, confidence = model.predict_confidence(X)
        return predicted, confidence, ""
    from terrainlog.models.calibration import class_scores

    codes, log_scores = class_scores(model, X, n_classes)
    confidence = np.clip(calibrator.confidence(log_scores, codes), 0.0, 1.0)
    return codes, confidence, calibrator.method


def _fitting(frame: pd.DataFrame, info: Any) -> tuple[pd.DataFrame, int]:
    """The segments a run's model can take, and how many are left out: a padded version's
    model takes none longer than its length (padding never cuts a segment)."""
    from terrainlog.datasets.steps import PAD

    if info.resample != PAD:
        return frame, 0
    fits = (frame["end_index"] - frame["start_index"]) <= info.length
    return frame[fits].reset_index(drop=True), int((~fits).sum())


def _arrays(store: Store, frame: pd.DataFrame, layout: Any, resample: str) -> tuple[Any, Any]:
    """X and the validity a train would see: a padded version's NaN tails count as valid
    (the per-step pipelines read them as the segments' ends)."""
    from terrainlog.datasets.arrays import read_segments
    from terrainlog.datasets.steps import PAD, own_steps, read_padded

    if resample != PAD:
        return read_segments(store, frame, layout)
    X, valid = read_padded(store, frame, layout)
    lengths = (frame["end_index"] - frame["start_index"]).to_numpy()
    return X, valid | ~own_steps(lengths, layout.length)


def estimated_attributes(
    model: Any, X: Any, taxonomy: Taxonomy
) -> tuple[list[dict[str, float]], Taxonomy]:
    """Each segment's estimated attributes, named and scaled as the module says, and the
    taxonomy to check them against: `taxonomy`, with the model's own attribute names it
    lacks added on [0, 1]. A model without `attributes` gives every segment none."""
    if not callable(getattr(model, "attributes", None)):
        return [{} for _ in range(len(X))], taxonomy
    rows: Sequence[dict[str, float]] = model.attributes(X)
    own = list(model.attribute_names_)
    named = list(taxonomy.attributes.values())[: len(own)]
    generic = own[len(named) :]
    out = []
    for row in rows:
        coordinates = np.clip([row[name] for name in own], 0.0, 1.0)
        values = {a.name: a.minimum + v * (a.maximum - a.minimum)
                  for a, v in zip(named, coordinates, strict=False)}  # fmt: skip
        values.update(zip(generic, coordinates[len(named) :].tolist(), strict=True))
        out.append({k: float(v) for k, v in values.items()})
    return out, _with_generic(taxonomy, generic)


def _with_generic(taxonomy: Taxonomy, names: list[str]) -> Taxonomy:
    """`taxonomy` with attributes `names` on [0, 1] where it lacks them."""
    from terrainlog.labels.taxonomy import Attribute

    missing = [n for n in names if n not in taxonomy.attributes]
    if not missing:
        return taxonomy
    added = {n: Attribute(n, "1", 0.0, 1.0, "a reduced coordinate of a model") for n in missing}
    return dataclasses.replace(taxonomy, attributes={**taxonomy.attributes, **added})
