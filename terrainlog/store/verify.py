"""`terrainlog store verify` and `terrainlog store log`: is the store whole, and how it grew."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from deltalake import DeltaTable

from terrainlog.errors import TerrainlogError
from terrainlog.store.objects import hash_file
from terrainlog.store.store import Store

__all__ = ["TableChange", "history", "verify"]


def verify(store: Store, *, deep: bool = True) -> list[str]:
    """Every fault of the store, one message each; an empty list means the store is whole.

    Checks that every object a row names exists with the right size (and, when `deep`, the
    right sha256, and that normalised files read with their CRCs), that no object is left
    without a row, that every segment lies inside an existing log, that every label event
    points at an existing segment, that ids are unique, and that no writer left staging or
    journal files behind.
    """
    problems: list[str] = []
    logs = store.logs.read().to_pylist()
    problems += _check_objects(store, logs, deep)
    problems += _check_segments(store, logs)
    problems += _check_labels(store)
    for folder in ("tmp", "journal"):
        leftovers = sorted(p.name for p in (store.root / folder).iterdir())
        if leftovers:
            problems.append(f"{folder}/: left behind by a writer: {', '.join(leftovers)}")
    return problems


def _check_objects(store: Store, logs: list[dict[str, Any]], deep: bool) -> list[str]:
    problems = []
    wanted: dict[str, tuple[str, int | None]] = {}
    for row in logs:
        wanted[row["object_sha256"]] = (f"log {row['log_id']} ({row['name']})", row["object_bytes"])
        for f in row["source_files"] or []:
            wanted.setdefault(
                f["sha256"], (f"source {f['path']} of log {row['log_id']}", f["bytes"])
            )
    if store.runs.exists():
        for run in (
            store.runs.read().select(["run_id", "model_sha256", "predictions_sha256"]).to_pylist()
        ):
            wanted[run["model_sha256"]] = (f"the model of run {run['run_id']}", None)
            wanted[run["predictions_sha256"]] = (f"the predictions of run {run['run_id']}", None)
    for sha, (owner, size) in sorted(wanted.items()):
        path = store.objects.path_of(sha)
        if not path.is_file():
            problems.append(f"object {sha[:16]}… of {owner} is missing")
        elif size is not None and path.stat().st_size != size:
            problems.append(
                f"object {sha[:16]}… of {owner} has {path.stat().st_size} bytes, "
                f"the table says {size}"
            )
        elif deep and hash_file(path)[0] != sha:
            problems.append(f"object {sha[:16]}… of {owner}: its bytes do not hash to its name")
    for path in sorted(store.objects.root.rglob("*")):
        if path.is_file() and path.parent.name + path.name not in wanted:
            problems.append(f"object {path.parent.name}{path.name[:14]}… belongs to no log or run")
    if deep:
        problems += _check_readable(store, logs)
    return problems


def _check_readable(store: Store, logs: list[dict[str, Any]]) -> list[str]:
    from terrainlog.normalized import NormalizedLog

    problems = []
    for row in logs:
        path = store.objects.path_of(row["object_sha256"])
        if not path.is_file():
            continue
        try:
            with NormalizedLog(path) as log:
                log.read_all()
        except (TerrainlogError, OSError) as exc:
            problems.append(f"log {row['log_id']} ({row['name']}): {exc}")
    return problems


def _check_segments(store: Store, logs: list[dict[str, Any]]) -> list[str]:
    problems = []
    counts = {r["log_id"]: r["sample_count"] for r in logs}
    table = store.segments.read()
    ids = table.column("segment_id").to_pylist()
    if len(set(ids)) != len(ids):
        problems.append(f"segments: {len(ids) - len(set(ids))} duplicate segment ids")
    for seg in table.select(["segment_id", "log_id", "start_index", "end_index"]).to_pylist():
        n = counts.get(seg["log_id"])
        if n is None:
            problems.append(f"segment {seg['segment_id']} points at no log ({seg['log_id']})")
        elif not 0 <= seg["start_index"] < seg["end_index"] <= n:
            problems.append(
                f"segment {seg['segment_id']} [{seg['start_index']}, "
                f"{seg['end_index']}) lies outside its log of {n} samples"
            )
    return problems


def _check_labels(store: Store) -> list[str]:
    problems = []
    segments = set(store.segments.read().column("segment_id").to_pylist())
    events = store.labels.read().select(["event_id", "segment_id"]).to_pylist()
    ids = [e["event_id"] for e in events]
    if len(set(ids)) != len(ids):
        problems.append(f"labels: {len(ids) - len(set(ids))} duplicate event ids")
    orphans = [e for e in events if e["segment_id"] not in segments]
    if orphans:
        problems.append(
            f"labels: {len(orphans)} events point at no segment (first: event "
            f"{orphans[0]['event_id']} for segment {orphans[0]['segment_id']})"
        )
    return problems


@dataclass(frozen=True)
class TableChange:
    table: str
    version: int
    time: datetime
    operation: str
    rows_added: int | None
    description: str


def history(store: Store) -> list[TableChange]:
    """Every version of every table of the store, oldest first."""
    changes = []
    for name in ("logs", "segments", "labels", "datasets", "runs"):
        path = store.root / "tables" / name
        if not DeltaTable.is_deltatable(str(path)):
            continue
        for entry in DeltaTable(str(path)).history():
            metrics = entry.get("operationMetrics") or {}
            changes.append(
                TableChange(
                    table=name,
                    version=int(entry["version"]),
                    time=datetime.fromtimestamp(entry["timestamp"] / 1000, UTC),
                    operation=str(entry.get("operation", "")),
                    rows_added=metrics.get("num_added_rows"),
                    description=str(entry.get("terrainlog.operation", "")),
                )
            )
    return sorted(changes, key=lambda c: (c.time, c.table, c.version))
