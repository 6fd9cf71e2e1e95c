"""The store: a folder of content-addressed objects and Delta tables.

Writes go through staging and a journal so that a failed or killed ingest leaves nothing
behind: workers write into tmp/<txn>/; a commit (under the store lock) writes a journal of the
objects it is about to place, places them, appends the rows in one Delta commit, and deletes
the journal. Opening the store rolls back any journal whose rows never landed and removes
staging folders whose owner is gone.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from terrainlog.errors import StoreError
from terrainlog.store.objects import ObjectStore, hash_file
from terrainlog.store.tables import (
    LABELS_SCHEMA,
    LOGS_SCHEMA,
    RUNS_SCHEMA,
    SEGMENTS_SCHEMA,
    Table,
)

__all__ = ["DEFAULT_STORE", "StagedLog", "Store", "source_event_id"]

DEFAULT_STORE = Path("terrainlog-store")
MARKER = "terrainlog-store.json"
STORE_FORMAT = 1


@dataclass
class StagedLog:
    """A log ready to commit: its logs-table row and the staged files of its objects."""

    row: dict[str, Any]
    objects: list[tuple[Path, str]] = field(default_factory=list)  # (staged file, sha256)
    segments: list[dict[str, Any]] = field(default_factory=list)


class Store:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.objects = ObjectStore(root)
        self.logs = Table(root / "tables" / "logs", LOGS_SCHEMA)
        self.segments = Table(root / "tables" / "segments", SEGMENTS_SCHEMA)
        self.labels = Table(root / "tables" / "labels", LABELS_SCHEMA)
        self.runs = Table(root / "tables" / "runs", RUNS_SCHEMA)

    @staticmethod
    def exists(root: Path) -> bool:
        return (Path(root) / MARKER).is_file()

    @classmethod
    def open(cls, root: Path, *, create: bool = False) -> Store:
        root = Path(root)
        marker = root / MARKER
        if not marker.is_file():
            if not create:
                raise StoreError(
                    f"{root}: not a terrainlog store (no {MARKER}); ingest something to create one"
                )
            if root.exists() and any(root.iterdir()):
                raise StoreError(f"{root}: folder exists, is not empty and is not a store")
            for sub in ("objects/sha256", "tables", "tmp", "journal"):
                (root / sub).mkdir(parents=True, exist_ok=True)
            marker.write_text(json.dumps({"format": STORE_FORMAT}) + "\n")
        fmt = json.loads(marker.read_text()).get("format")
        if fmt != STORE_FORMAT:
            raise StoreError(f"{root}: store format {fmt}, this terrainlog reads {STORE_FORMAT}")
        store = cls(root)
        store.recover()
        return store

    @contextmanager
    def lock(self) -> Iterator[None]:
        """The store-wide writer lock (an flock, released if the process dies)."""
        with (self.root / ".lock").open("a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    @contextmanager
    def staging(self) -> Iterator[Path]:
        """A private staging folder, removed on exit; its flock marks it as in use."""
        folder = self.root / "tmp" / uuid.uuid4().hex
        folder.mkdir(parents=True)
        with (folder / ".owner").open("w") as owner:
            fcntl.flock(owner, fcntl.LOCK_EX)
            try:
                yield folder
            finally:
                shutil.rmtree(folder, ignore_errors=True)

    def recover(self) -> None:
        """Undo what a killed writer left: stale staging folders and unfinished commits."""
        with self.lock():
            for folder in (self.root / "tmp").iterdir():
                if _abandoned(folder):
                    shutil.rmtree(folder, ignore_errors=True)
            journals = sorted((self.root / "journal").glob("*.json"))
            if not journals:
                return
            committed = self.log_ids()
            referenced = self._referenced_objects()
            for journal in journals:
                entry = json.loads(journal.read_text())
                dead = sorted(set(entry["log_ids"]) - committed)
                if dead:
                    for sha in entry["placed"]:
                        if sha not in referenced:
                            self.objects.remove(sha)
                    self._drop_segments_of(dead)
                journal.unlink()

    def _drop_segments_of(self, log_ids: list[str]) -> None:
        """Segments (and their source labels) a killed commit appended before its log rows."""
        segments = self.segments.read()
        doomed = segments.filter(pc.is_in(segments.column("log_id"), value_set=pa.array(log_ids)))
        if doomed.num_rows == 0:
            return
        ids = doomed.column("segment_id").to_pylist()
        self.segments.delete("log_id", log_ids, "roll back a killed ingest")
        if self.labels.exists():
            self.labels.delete("segment_id", ids, "roll back a killed ingest: source labels")

    def put_object(self, path: Path) -> str:
        """Place one file (a model, a prediction table) into objects/; returns its sha256."""
        sha, _size = hash_file(path)
        with self.lock():
            self.objects.place(path, sha)
        return sha

    def _referenced_objects(self) -> set[str]:
        table = self.logs.read()
        refs = set(table.column("object_sha256").to_pylist())
        if self.runs.exists():
            runs = self.runs.read()
            refs.update(runs.column("model_sha256").to_pylist())
            refs.update(runs.column("predictions_sha256").to_pylist())
        for files in table.column("source_files").to_pylist():
            refs.update(f["sha256"] for f in files or [])
        return refs

    def log_ids(self) -> set[str]:
        return set(self.logs.read().column("log_id").to_pylist())

    def logs_table(self) -> pa.Table:
        return self.logs.read()

    def commit_logs(self, staged: list[StagedLog], description: str) -> list[str]:
        """Place the objects and append the rows of `staged` atomically; returns new log ids.

        Logs already in the store (same id) are skipped, so ingesting the same bytes twice
        changes nothing.
        """
        with self.lock():
            present = self.log_ids()
            fresh = [s for s in staged if s.row["log_id"] not in present]
            if not fresh:
                return []
            journal = self.root / "journal" / f"{uuid.uuid4().hex}.json"
            paths = {sha: path for item in fresh for path, sha in item.objects}
            placed = [sha for sha in paths if not self.objects.has(sha)]
            # Recorded before any object appears, so recovery can take them all back.
            _write_synced(journal, {"log_ids": [s.row["log_id"] for s in fresh], "placed": placed})
            for sha in placed:
                self.objects.place(paths[sha], sha)
            # Segments first: until the log rows land they point at no log, and readers join
            # on logs; a retry after a kill skips the ids already there.
            self._append_segments([seg for s in fresh for seg in s.segments], description)
            self.logs.append([s.row for s in fresh], description)
            journal.unlink()
            return [s.row["log_id"] for s in fresh]

    def segment_ids(self) -> set[str]:
        return set(self.segments.read().column("segment_id").to_pylist())

    def segments_table(self) -> pa.Table:
        """Segments of the logs in the store (rows of a log whose commit died are left out)."""
        table = self.segments.read()
        logs = pa.array(sorted(self.log_ids()), pa.string())
        return table.filter(pc.is_in(table.column("log_id"), value_set=logs))

    def add_segments(self, rows: list[dict[str, Any]], description: str) -> int:
        """Append segments of logs already in the store; ids already present are skipped."""
        with self.lock():
            return self._append_segments(rows, description)

    def _append_segments(self, rows: list[dict[str, Any]], description: str) -> int:
        if not rows:
            return 0
        present = self.segment_ids()
        fresh = [r for r in rows if r["segment_id"] not in present]
        unique = list({r["segment_id"]: r for r in fresh}.values())
        if unique:
            self.segments.append(unique, description)
            self._append_source_labels(unique, description)
        return len(unique)

    def _append_source_labels(self, segments: list[dict[str, Any]], description: str) -> None:
        """The labels that came with the logs become `source` events (ids derived from the
        segment and label, so a retried commit adds none twice)."""
        now = datetime.now(UTC)
        events = [
            {
                "event_id": source_event_id(seg["segment_id"], seg["label"]),
                "segment_id": seg["segment_id"],
                "label": seg["label"],
                "author": "source",
                "time": now,
                "origin": "source",
                "confidence": seg["purity"],
                "note": None,
                "attributes": None,
            }
            for seg in segments
            if seg.get("label")
        ]
        if events:
            have = set(self.labels.read().column("event_id").to_pylist())
            events = [e for e in events if e["event_id"] not in have]
        if events:
            self.labels.append(events, f"{description}: source labels")


def source_event_id(segment_id: str, label: str) -> str:
    return hashlib.sha256(f"terrainlog-source-label|{segment_id}|{label}".encode()).hexdigest()[:16]


def _write_synced(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w") as f:
        json.dump(data, f)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def _abandoned(folder: Path) -> bool:
    owner = folder / ".owner"
    if not owner.exists():
        return True
    with owner.open("a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(handle, fcntl.LOCK_UN)
        return True
