"""`terrainlog models`: the current model per name, its history, and manual promotion and
rollback (each one appended event of `model_events`, under the retrain lock)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from terrainlog.retrain.lock import retrain_lock
from terrainlog.retrain.records import ModelError, ModelEvent, RetrainTables, event_row
from terrainlog.store import Store

__all__ = [
    "ModelSummary",
    "model_failures",
    "model_history",
    "models_summary",
    "promote_run",
    "rollback",
]


@dataclass(frozen=True)
class ModelSummary:
    name: str
    current: ModelEvent | None
    run: dict[str, Any] | None
    retrains: int

    def as_json(self) -> dict[str, Any]:
        metrics = json.loads(self.run["metrics"]) if self.run else {}
        return {
            "name": self.name,
            "run_id": self.current.run_id if self.current else None,
            "action": self.current.action if self.current else None,
            "since": self.current.time.isoformat() if self.current else None,
            "pipeline": self.run["pipeline"] if self.run else None,
            "dataset": self.run["dataset"] if self.run else None,
            "accuracy": metrics.get("accuracy"),
            "macro_f1": metrics.get("macro_f1"),
            "retrains": self.retrains,
        }


def models_summary(store: Store) -> list[ModelSummary]:
    """Every model name with its current run."""
    tables = RetrainTables(store)
    out = []
    for name in tables.names():
        current = tables.current(name)
        run = tables.run_row(current.run_id) if current else None
        out.append(ModelSummary(name, current, run, len(tables.records_of(name))))
    return out


def _known(tables: RetrainTables, name: str, hint: str = "") -> None:
    if name not in tables.names():
        known = ", ".join(tables.names()) or "none yet (run `terrainlog retrain`)"
        raise ModelError(f"{tables.store.root}: no model named {name!r}; models: {known}{hint}")


def model_history(store: Store, name: str) -> tuple[list[ModelEvent], list[dict[str, Any]]]:
    """The model's events and its retrain records, oldest first."""
    tables = RetrainTables(store)
    _known(tables, name)
    return tables.events_of(name), tables.records_of(name)


def model_failures(store: Store, name: str) -> list[dict[str, Any]]:
    """The model's failed retrains that recorded a dataset version, oldest first."""
    return RetrainTables(store).failures_of(name)


def promote_run(
    store: Store,
    name: str,
    run_id: str,
    *,
    reason: str,
    author: str,
    wait: float = 0.0,
    create: bool = False,
) -> ModelEvent:
    """Make run `run_id` the current model `name` by hand; a name no model has yet is
    refused unless `create` (a mistyped name would start a model of its own)."""
    tables = RetrainTables(store)
    with retrain_lock(store.root, f"models promote {name}", wait=wait):
        if not create:
            _known(tables, name, f" (give --create to start a model named {name!r})")
        run = tables.run_row(run_id)
        return _append(
            tables,
            name,
            "promote",
            run["run_id"],
            reason=reason or "promoted by hand",
            author=author,
        )


def rollback(
    store: Store,
    name: str,
    *,
    to: str | None = None,
    reason: str = "",
    author: str,
    wait: float = 0.0,
) -> ModelEvent:
    """Make the run before the current one (or run `to`) current again, as a new event."""
    tables = RetrainTables(store)
    with retrain_lock(store.root, f"models rollback {name}", wait=wait):
        _known(tables, name)
        current = tables.current(name)
        if to is not None:
            target = tables.run_row(to)["run_id"]
        else:
            target = _previous_run(tables.events_of(name))
        if current is not None and target == current.run_id:
            raise ModelError(f"model {name}: run {target} is already current")
        why = reason or f"rolled back from run {current.run_id if current else 'none'}"
        return _append(tables, name, "rollback", target, reason=why, author=author)


def _previous_run(events: list[ModelEvent]) -> str:
    """The run that was current before the current one (walking past rollbacks' targets)."""
    if not events:
        raise ModelError("no model events: nothing to roll back")
    current = events[-1].run_id
    for event in reversed(events[:-1]):
        if event.run_id != current:
            return event.run_id
    raise ModelError(
        f"model {events[-1].name}: run {current} is the only model it has had; nothing to roll "
        "back to (give --to RUN)"
    )


def _append(
    tables: RetrainTables, name: str, action: str, run_id: str, *, reason: str, author: str
) -> ModelEvent:
    current = tables.current(name)
    row = event_row(
        name,
        tables.next_seq(name),
        action,
        run_id,
        previous=current.run_id if current else None,
        reason=reason,
        author=author,
    )
    tables.events.append([row], f"models {action} {name} {run_id}")
    return ModelEvent(**{k: row[k] for k in list(row)[1:]})
