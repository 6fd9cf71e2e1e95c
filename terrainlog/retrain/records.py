"""What retraining keeps in the store: four append-only Delta tables.

- `tables/retrain_records`: one row per retrain that did work: the dataset version, every
  candidate's run and score, the champion's score on the same folds, the decision and why.
- `tables/model_events`: which run is a model's current one: promotions (by a retrain or by
  hand), refreshes (a kept champion refitted on new data) and rollbacks. A model's current run
  is its newest event's run; nothing is ever rewritten.
- `tables/retrain_cursor`: per model name, the table versions and index hash the last retrain
  saw, and its config hash: a retrain whose inputs are still those has nothing to do.
- `tables/retrain_failures`: one row per retrain that failed: when, why, and the dataset
  version it recorded before failing (if any), so `models show` names that version even
  when the model has no record or event yet.

Rows are written through `Store.transaction` by the retrain loop (a kill leaves before or
after); `models promote` and `models rollback` append one event each.
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import pyarrow as pa

from terrainlog.errors import TerrainlogError
from terrainlog.store import Store, Table

__all__ = [
    "CURSOR_SCHEMA",
    "EVENTS_SCHEMA",
    "FAILURES_SCHEMA",
    "RECORDS_SCHEMA",
    "Cursor",
    "ModelError",
    "ModelEvent",
    "RetrainTables",
    "event_row",
    "failure_row",
    "new_id",
    "run_score",
]

_TIME = pa.timestamp("us", tz="UTC")

RECORDS_SCHEMA = pa.schema(
    [
        pa.field("retrain_id", pa.string(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("started_at", _TIME, nullable=False),
        pa.field("finished_at", _TIME, nullable=False),
        pa.field("config_sha256", pa.string(), nullable=False),
        pa.field("dataset", pa.string(), nullable=False),  # NAME@N
        pa.field("dataset_sha256", pa.string(), nullable=False),
        pa.field("logs_version", pa.int64(), nullable=False),
        pa.field("segments_version", pa.int64(), nullable=False),
        pa.field("labels_version", pa.int64(), nullable=True),
        pa.field("metric", pa.string(), nullable=False),
        pa.field("margin", pa.float64(), nullable=False),
        pa.field("champion_run", pa.string(), nullable=True),  # current before this retrain
        pa.field("champion_refit_run", pa.string(), nullable=True),  # its config on this version
        pa.field("champion_score", pa.float64(), nullable=True),  # on this version's folds
        pa.field("challenger_run", pa.string(), nullable=True),
        pa.field("challenger_score", pa.float64(), nullable=True),
        pa.field("candidates", pa.string(), nullable=False),  # JSON list
        pa.field("decision", pa.string(), nullable=False),  # first|promoted|refreshed|kept
        pa.field("reason", pa.string(), nullable=False),
        pa.field("current_run", pa.string(), nullable=True),  # after this retrain
        pa.field("changes", pa.string(), nullable=False),  # JSON: the data since the last one
        pa.field("report", pa.string(), nullable=True),  # folder of report.html / report.md
    ]
)

EVENTS_SCHEMA = pa.schema(
    [
        pa.field("event_id", pa.string(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("seq", pa.int64(), nullable=False),  # per name, from 1
        pa.field("time", _TIME, nullable=False),
        pa.field("action", pa.string(), nullable=False),  # promote|refresh|rollback
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("previous_run", pa.string(), nullable=True),
        pa.field("reason", pa.string(), nullable=False),
        pa.field("retrain_id", pa.string(), nullable=True),  # null: by hand
        pa.field("author", pa.string(), nullable=False),
    ]
)

CURSOR_SCHEMA = pa.schema(
    [
        pa.field("cursor_id", pa.string(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("time", _TIME, nullable=False),
        pa.field("retrain_id", pa.string(), nullable=False),
        pa.field("config_sha256", pa.string(), nullable=False),
        pa.field("logs_version", pa.int64(), nullable=False),
        pa.field("segments_version", pa.int64(), nullable=False),
        pa.field("labels_version", pa.int64(), nullable=True),
        pa.field("index_sha256", pa.string(), nullable=False),
    ]
)


FAILURES_SCHEMA = pa.schema(
    [
        pa.field("failure_id", pa.string(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("time", _TIME, nullable=False),
        pa.field("config_sha256", pa.string(), nullable=False),
        pa.field("dataset", pa.string(), nullable=True),  # NAME@N it recorded, or null
        pa.field("error", pa.string(), nullable=False),
    ]
)


class ModelError(TerrainlogError):
    """A models request that cannot be met (unknown name or run, nothing to roll back to)."""


def new_id() -> str:
    return uuid.uuid4().hex[:12]


@dataclass(frozen=True)
class ModelEvent:
    name: str
    seq: int
    time: datetime
    action: str
    run_id: str
    previous_run: str | None
    reason: str
    retrain_id: str | None
    author: str


@dataclass(frozen=True)
class Cursor:
    """The inputs the last retrain of a model saw."""

    retrain_id: str
    config_sha256: str
    versions: tuple[int, int, int | None]  # logs, segments, labels
    index_sha256: str


def event_row(
    name: str,
    seq: int,
    action: str,
    run_id: str,
    *,
    previous: str | None,
    reason: str,
    retrain_id: str | None = None,
    author: str = "terrainlog retrain",
) -> dict[str, Any]:
    return {
        "event_id": new_id(),
        "name": name,
        "seq": seq,
        "time": datetime.now(UTC),
        "action": action,
        "run_id": run_id,
        "previous_run": previous,
        "reason": reason,
        "retrain_id": retrain_id,
        "author": author,
    }


def failure_row(name: str, config_sha: str, dataset: str | None, error: str) -> dict[str, Any]:
    return {
        "failure_id": new_id(),
        "name": name,
        "time": datetime.now(UTC),
        "config_sha256": config_sha,
        "dataset": dataset,
        "error": error,
    }


class RetrainTables:
    """The four retrain tables of one store, and what they say."""

    def __init__(self, store: Store) -> None:
        self.store = store
        tables = store.root / "tables"
        self.records = Table(tables / "retrain_records", RECORDS_SCHEMA)
        self.events = Table(tables / "model_events", EVENTS_SCHEMA)
        self.cursor = Table(tables / "retrain_cursor", CURSOR_SCHEMA)
        self.failures = Table(tables / "retrain_failures", FAILURES_SCHEMA)

    def events_of(self, name: str | None = None) -> list[ModelEvent]:
        rows = self.events.read().to_pylist()
        out = [ModelEvent(**{k: r[k] for k in EVENTS_SCHEMA.names[1:]}) for r in rows]
        chosen = [e for e in out if name is None or e.name == name]
        return sorted(chosen, key=lambda e: (e.name, e.seq))

    def names(self) -> list[str]:
        """Every model name an event, a record or a failed retrain has."""
        named = {e.name for e in self.events_of()} | {r["name"] for r in self.records_of()}
        return sorted(named | {f["name"] for f in self.failures_of()})

    def failures_of(self, name: str | None = None) -> list[dict[str, Any]]:
        """The failed retrains of model `name` (of all models: None), oldest first."""
        rows = self.failures.read().to_pylist()
        chosen = [r for r in rows if name is None or r["name"] == name]
        return sorted(chosen, key=lambda r: r["time"])

    def current(self, name: str) -> ModelEvent | None:
        """The newest event of model `name` (its run is the current model), or None."""
        events = self.events_of(name)
        return events[-1] if events else None

    def next_seq(self, name: str) -> int:
        events = self.events_of(name)
        return events[-1].seq + 1 if events else 1

    def records_of(self, name: str | None = None) -> list[dict[str, Any]]:
        rows = self.records.read().to_pylist()
        chosen = [r for r in rows if name is None or r["name"] == name]
        return sorted(chosen, key=lambda r: r["finished_at"])

    def last_cursor(self, name: str) -> Cursor | None:
        rows = [r for r in self.cursor.read().to_pylist() if r["name"] == name]
        if not rows:
            return None
        row = max(rows, key=lambda r: r["time"])
        return Cursor(
            retrain_id=row["retrain_id"],
            config_sha256=row["config_sha256"],
            versions=(row["logs_version"], row["segments_version"], row["labels_version"]),
            index_sha256=row["index_sha256"],
        )

    def cursor_row(
        self, name: str, retrain_id: str, config_sha: str, cursor: Cursor
    ) -> dict[str, Any]:
        logs, segments, labels = cursor.versions
        return {
            "cursor_id": new_id(),
            "name": name,
            "time": datetime.now(UTC),
            "retrain_id": retrain_id,
            "config_sha256": config_sha,
            "logs_version": logs,
            "segments_version": segments,
            "labels_version": labels,
            "index_sha256": cursor.index_sha256,
        }

    def run_row(self, run_id: str) -> dict[str, Any]:
        """The runs-table row of `run_id` (a unique prefix will do)."""
        runs = self.store.runs.read().to_pylist() if self.store.runs.exists() else []
        hits = [r for r in runs if r["run_id"].startswith(run_id)]
        if len(hits) != 1:
            raise ModelError(f"{self.store.root}: {len(hits)} runs match {run_id!r}")
        row: dict[str, Any] = hits[0]
        return row


def run_score(run: dict[str, Any], metric: str) -> float:
    """A run's pooled out-of-fold `metric` from its recorded metrics."""
    return float(json.loads(run["metrics"])[metric])
