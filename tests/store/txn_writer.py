"""A process for the store's kill and race tests.

    python txn_writer.py train STORE KILL_AT   a train-like transaction, SIGKILLed at step KILL_AT
    python txn_writer.py create STORE NAME GO  wait for the file GO, create the store, add a row

Steps of the train-like transaction: 1 journal, 2 and 3 the two objects, 4 the label events,
5 the run row, 6 after the run row (before the journal goes); any other number: no kill.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import pyarrow as pa

from terrainlog.store import Store, Table, journal, objects, tables
from terrainlog.store.files import StorePath, store_location

NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])
STEPS = [0]  # steps taken so far


def kill_at(wanted: int) -> None:
    """Wrap the transaction's steps so that the process SIGKILLs itself at step `wanted`."""

    def tick() -> None:
        STEPS[0] += 1
        if STEPS[0] == wanted:
            os.kill(os.getpid(), signal.SIGKILL)

    def before(fn: Any) -> Any:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            tick()
            return fn(*args, **kwargs)

        return wrapped

    journal.write_synced = before(journal.write_synced)
    objects.ObjectStore.place = before(objects.ObjectStore.place)  # type: ignore[method-assign]
    append = tables.Table.append

    def append_then_tick(self: Table, *args: Any, **kwargs: Any) -> int:
        tick()
        version = append(self, *args, **kwargs)
        if self.path.name == "runs":
            tick()
        return version

    tables.Table.append = append_then_tick  # type: ignore[method-assign]


def run_row(run_id: str, model: str, predictions: str) -> dict[str, Any]:
    from datetime import UTC, datetime

    return {
        "run_id": run_id,
        "created_at": datetime.now(UTC),
        "dataset": "d@0",
        "dataset_sha256": "0" * 64,
        "pipeline": "test",
        "params": "{}",
        "seed": 0,
        "split": "run, 2 folds",
        "classes": ["ice"],
        "metrics": "{}",
        "fold_metrics": "[]",
        "fit_seconds": 0.0,
        "model_sha256": model,
        "predictions_sha256": predictions,
        "terrainlog_version": "test",
    }


def train(root: StorePath, wanted: int) -> None:
    store = Store.open(root)
    segment = store.segments_table().column("segment_id")[0].as_py()
    kill_at(wanted)
    with store.staging() as folder:
        (folder / "model").write_bytes(b"a model " * 1000)
        (folder / "predictions").write_bytes(b"oof predictions " * 500)
        with store.transaction("train run r1") as tx:
            model = tx.place_object(folder / "model")
            predictions = tx.place_object(folder / "predictions")
            tx.append(store.labels, [model_event(segment)])
            tx.append(store.runs, [run_row("r1", model, predictions)])


def model_event(segment: str) -> dict[str, Any]:
    from datetime import UTC, datetime

    return {
        "event_id": "model-r1-event",
        "segment_id": segment,
        "label": "ice",
        "author": "model",
        "time": datetime.now(UTC),
        "origin": "model:r1",
        "confidence": 0.9,
        "note": None,
        "attributes": None,
    }


def create(root: StorePath, name: str, go: Path) -> None:
    while not go.exists():
        time.sleep(0.001)
    store = Store.open(root, create=True)
    with store.transaction(f"note {name}") as tx:
        tx.append(Table(root / "tables" / "notes", NOTES), [{"note_id": name, "text": "hi"}])


if __name__ == "__main__":
    what, where = sys.argv[1], store_location(sys.argv[2])
    if what == "train":
        train(where, int(sys.argv[3]))
    else:
        create(where, sys.argv[3], Path(sys.argv[4]))
