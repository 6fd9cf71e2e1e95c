"""`terrainlog predict`: a stored model labels segments as `model:<run id>` events."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pandas as pd

from terrainlog.errors import TerrainlogError
from terrainlog.store import Store

__all__ = ["predict"]


def _segments_of(
    store: Store, kind: str, params: str | None, log_ids: list[str] | None
) -> pd.DataFrame:
    logs = store.logs_table().to_pandas()[["log_id", "name", "object_sha256"]]
    if log_ids:
        chosen = logs[logs.log_id.map(lambda i: any(i.startswith(p) for p in log_ids))]
        unknown = [p for p in log_ids if not logs.log_id.str.startswith(p).any()]
        if unknown:
            raise TerrainlogError(f"{store.root}: no log with id {unknown[0]!r}")
        logs = chosen
    segments = store.segments_table().to_pandas()
    segments = segments[segments.kind == kind]
    if params is not None:
        segments = segments[segments.params == params]
    frame = segments.merge(logs.rename(columns={"name": "log_name"}), on="log_id")
    ordered: pd.DataFrame = frame.sort_values(["log_id", "start_index"]).reset_index(drop=True)
    return ordered


def predict(
    store: Store, run_id: str, log_ids: list[str] | None = None, author: str = "terrainlog predict"
) -> int:
    """Label every segment of the run's kind in `log_ids` (default: all); returns the count.

    The model is loaded from its object after checking its sha256; its predictions go into the
    labels table as events of origin `model:<run id>` with the model's confidence, which the
    labelling UI can show as suggestions and sort by.
    """
    from terrainlog.datasets import load_index
    from terrainlog.datasets.arrays import Layout, read_segments
    from terrainlog.labels.events import LabelEvent, append_events
    from terrainlog.models.persist import load_model

    runs = store.runs.read().to_pylist() if store.runs.exists() else []
    hits = [r for r in runs if r["run_id"].startswith(run_id)]
    if len(hits) != 1:
        raise TerrainlogError(f"{store.root}: {len(hits)} runs match {run_id!r}")
    run = hits[0]
    info, index = load_index(store, run["dataset"])
    params = index.frame["params"].iloc[0] if "params" in index.frame.columns else None
    frame = _segments_of(store, info.spec.kind, params, log_ids)
    if frame.empty:
        return 0
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    X, _valid = read_segments(store, frame, layout)
    model: Any = load_model(store.objects.path_of(run["model_sha256"]), run["model_sha256"])
    predicted = np.asarray(model.predict(X), dtype=np.int64)
    confidence = (
        np.asarray(model.predict_proba(X)).max(axis=1)
        if hasattr(model, "predict_proba")
        else np.full(len(predicted), np.nan)
    )
    classes = run["classes"]
    events = [
        LabelEvent(
            segment_id=str(seg),
            label=classes[int(p)],
            author=author,
            origin=f"model:{run['run_id']}",
            confidence=None if np.isnan(c) else float(c),
            note=json.dumps({"dataset": run["dataset"], "pipeline": run["pipeline"]}),
        )
        for seg, p, c in zip(frame["segment_id"], predicted, confidence, strict=True)
    ]
    append_events(store, events, description=f"predict with run {run['run_id']}")
    return len(events)
