"""Multi-step writes that a kill cannot leave half done: `Store.transaction`.

    with store.transaction("train run 3f2a") as tx:
        model_sha = tx.place_object(model_file)           # hashed now, placed at commit
        tx.append(store.runs, [{..., "model_sha256": model_sha}])   # key: the first column

The body only *plans*: `place_object` hashes the file and returns its sha256, `append` records
rows. Leaving the block without an exception commits, under the store lock:

1. the journal `journal/<txn>.json` is written (fsynced, renamed into place): the objects it
   will place and, per append, the table, its key column and the keys of its rows;
2. the objects are moved into objects/ (a staged file is moved, so stage it on the store's
   filesystem, e.g. in `store.staging()`, where moving is a rename). Staged files need not be
   synced by their writers: one syncfs after the renames makes the whole batch durable, its
   files' bytes and the folders they were renamed into, before any Delta commit names them
   (a crash before that sync finds the journal, which rolls the objects back);
3. the appends run in order, one Delta commit each (tagged `terrainlog.txn`);
4. the journal is removed.

The last append is the commit point. Recovery (`Store.open`, under the lock) reads each
journal left by a dead writer: if the last append's keys are all in its table, everything
before it landed too and the journal is simply removed (roll forward); otherwise the rows of
the earlier appends are deleted by key and the objects it placed are removed unless a row
refers to them (roll back). A SIGKILL at any point thus leaves the store as before the
transaction or as after it, never with an orphan object or a partial set of rows.

An exception in the body, or in a step before the commit point, rolls back in-process the
same way. The keys of an append must be new to its table (checked before anything is
written), so a roll-back deletes nothing that was there before.

On an S3 store the same steps run with S3's own atomic operations: the journal is one PUT
(an object appears whole or not at all), an object is one PUT that refuses to overwrite,
nothing needs syncing, and the lock is a lease object (files.Lease).
"""

from __future__ import annotations

import json
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from terrainlog.errors import StoreError
from terrainlog.store.damage import Fault, StoreDamageError
from terrainlog.store.files import StorePath, relative, write_atomic
from terrainlog.store.objects import hash_file
from terrainlog.store.tables import Table

if TYPE_CHECKING:
    from terrainlog.store.store import Store

__all__ = [
    "JOURNAL_FORMAT",
    "Append",
    "Transaction",
    "journal_entries",
    "read_journal",
    "recover_journal",
]

JOURNAL_FORMAT = 2


@dataclass
class Append:
    """Rows for one table, identified by the values of their key column."""

    table: Table
    rows: list[dict[str, Any]]
    key: str
    _keys: list[str] | None = field(default=None, repr=False, compare=False)

    def keys(self) -> list[str]:
        if self._keys is None:  # asked for by the check and by the journal
            self._keys = [str(r[self.key]) for r in self.rows]
        return self._keys


@dataclass
class Transaction:
    """A planned multi-step write; see the module's docstring."""

    store: Store
    description: str
    txn: str = field(default_factory=lambda: uuid.uuid4().hex)
    objects: dict[str, Path] = field(default_factory=dict)  # sha256 -> staged file
    appends: list[Append] = field(default_factory=list)
    committed: bool = False

    def __enter__(self) -> Transaction:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None and not self.committed:
            self.commit()

    def place_object(self, staged: Path, sha256: str | None = None) -> str:
        """Plan to move `staged` into objects/; returns its sha256 (hashed now unless given)."""
        sha = sha256 or hash_file(staged)[0]
        self.objects.setdefault(sha, staged)
        return sha

    def append(self, table: Table, rows: list[dict[str, Any]], key: str | None = None) -> None:
        """Plan one Delta commit of `rows` to `table`; `key` (default: the schema's first
        column) identifies them for recovery."""
        if rows:
            self.appends.append(Append(table, list(rows), key or table.schema.names[0]))

    def commit(self) -> None:
        """Journal, place, append, forget the journal (under the store lock)."""
        if self.committed:
            raise StoreError(f"transaction {self.txn} ({self.description}) already committed")
        with self.store.lock():
            self._refuse_present_keys()
            placed = [sha for sha in self.objects if not self.store.objects.has(sha)]
            journal = self.store.root / "journal" / f"{self.txn}.json"
            journal.parent.mkdir(exist_ok=True)
            write_synced(journal, self._entry(placed))
            try:
                for sha in placed:
                    self.store.objects.place(self.objects[sha], sha)
                if placed:
                    self.store.sync()  # their bytes and folders, in one call
                for step in self.appends:
                    step.table.append(step.rows, self.description, txn=self.txn)
            except BaseException:
                recover_journal(self.store, journal)
                raise
            journal.unlink()
            for sha, staged in self.objects.items():
                if sha not in placed:
                    staged.unlink(missing_ok=True)  # already there: the staged copy is spare
        self.committed = True

    def _refuse_present_keys(self) -> None:
        for step in self.appends:
            present = set(step.keys()) & step.table.keys(step.key)
            if present:
                raise StoreError(
                    f"{step.table.path}: {len(present)} rows of this {self.description!r} are "
                    f"there already ({step.key} {sorted(present)[0]}); nothing was written"
                )

    def _entry(self, placed: list[str]) -> dict[str, Any]:
        root = self.store.root
        return {
            "format": JOURNAL_FORMAT,
            "txn": self.txn,
            "description": self.description,
            "placed": placed,
            "appends": [
                {
                    "table": relative(step.table.path, root),
                    "key": step.key,
                    "values": step.keys(),
                }
                for step in self.appends
            ],
        }


def key_values(table: StorePath, key: str) -> frozenset[str]:
    """Every value of column `key` in the table at `table` (empty when it has no commit)."""
    return Table(table, pa.schema([pa.field(key, pa.string())])).keys(key)


def journal_entries(root: StorePath) -> list[StorePath]:
    """The journal files of the store at `root`, in name order."""
    found: list[StorePath] = list((root / "journal").glob("*.json"))
    return sorted(found, key=str)


def read_journal(path: StorePath) -> dict[str, Any]:
    """A journal entry in the current form (older ingest journals are translated)."""
    try:
        entry = json.loads(path.read_text())
        if not isinstance(entry, dict):
            raise ValueError("not an object")
        if "appends" not in entry:  # format 1: one ingest commit
            entry = {
                "format": 1,
                "txn": path.stem,
                "description": "ingest",
                "placed": list(entry["placed"]),
                "appends": [{"table": "tables/logs", "key": "log_id", "values": entry["log_ids"]}],
            }
        for step in entry["appends"]:
            _ = (str(step["table"]), str(step["key"]), [str(v) for v in step["values"]])
        _ = [str(s) for s in entry["placed"]]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise StoreDamageError.of(
            Fault(
                "journal-corrupt",
                path,
                f"a journal entry that does not read ({exc}); a writer may have been cut off "
                "mid-commit: check with `terrainlog store verify`, then remove the file",
            )
        ) from exc
    return entry


def recover_journal(store: Store, path: StorePath) -> str:
    """Finish or undo the transaction of the journal at `path` (the caller holds the lock);
    returns "forward" or "back"."""
    entry = read_journal(path)
    appends = entry["appends"]
    done = bool(appends) and _landed(store, appends[-1])
    if not done:
        for step in reversed(appends):
            _undo(store, step, entry)
        referenced = store.referenced_objects()
        for sha in entry["placed"]:
            if sha not in referenced:
                store.objects.remove(sha)
    path.unlink()
    return "forward" if done else "back"


def _landed(store: Store, step: dict[str, Any]) -> bool:
    wanted = {str(v) for v in step["values"]}
    return wanted <= key_values(store.root / step["table"], step["key"])


def _undo(store: Store, step: dict[str, Any], entry: dict[str, Any]) -> None:
    path = store.root / step["table"]
    present = sorted({str(v) for v in step["values"]} & key_values(path, step["key"]))
    note = f"roll back {entry['description']} ({entry['txn']})"
    if present:
        Table(path, pa.schema([])).delete(step["key"], present, note)
    if entry["format"] == 1 and step["table"] == "tables/logs":
        store.drop_segments_of([str(v) for v in step["values"]], note)


def write_synced(path: StorePath, data: dict[str, Any]) -> None:
    """Write JSON so that `path` holds all of it or does not exist."""
    write_atomic(path, json.dumps(data).encode())
