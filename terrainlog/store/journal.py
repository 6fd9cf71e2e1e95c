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
import re
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote

import pyarrow as pa

from terrainlog.errors import StoreError
from terrainlog.store.damage import Fault, StoreDamageError, parquet_input
from terrainlog.store.files import StorePath, confined, read_small, relative, write_atomic
from terrainlog.store.objects import hash_file
from terrainlog.store.tables import Table

if TYPE_CHECKING:
    from terrainlog.store.store import Store

__all__ = [
    "JOURNAL_FORMAT",
    "Append",
    "Transaction",
    "invalid",
    "journal_entries",
    "journal_fault",
    "quarantine",
    "quarantine_fault",
    "quarantined",
    "read_journal",
    "recover_journal",
]

JOURNAL_FORMAT = 2
QUARANTINE = "quarantine"  # journal/quarantine/: entries never to be applied
_TXN = re.compile(r"[0-9a-f]{32}")
_SHA256 = re.compile(r"[0-9a-f]{64}")
_TABLE = re.compile(r"tables/[a-z][a-z0-9_]*")
_COLUMN = re.compile(r"[a-z_][a-z0-9_]*")


@dataclass
class Append:
    """Rows for one table, identified by the values of their key column."""

    table: Table
    rows: list[dict[str, Any]] | pa.Table
    key: str
    _keys: list[str] | None = field(default=None, repr=False, compare=False)

    def keys(self) -> list[str]:
        if self._keys is None:  # asked for by the check and by the journal
            if isinstance(self.rows, pa.Table):
                self._keys = [str(v) for v in self.rows.column(self.key).to_pylist()]
            else:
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

    def append(
        self, table: Table, rows: list[dict[str, Any]] | pa.Table, key: str | None = None
    ) -> None:
        """Plan one Delta commit of `rows` (dicts, or an Arrow table of the table's columns)
        to `table`; `key` (default: the schema's first column) identifies them for
        recovery."""
        if len(rows):
            kept = rows if isinstance(rows, pa.Table) else list(rows)
            self.appends.append(Append(table, kept, key or table.schema.names[0]))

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
                for number, step in enumerate(self.appends, 1):
                    tag = f"{self.txn}/{number}/{len(self.appends)}"  # the step, for recovery
                    step.table.append(step.rows, self.description, txn=tag)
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
            present = step.table.present(step.key, step.keys())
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


def quarantined(root: StorePath) -> list[StorePath]:
    """The journal entries moved aside (journal/quarantine/) for a person to look at."""
    folder = root / "journal" / QUARANTINE
    found: list[StorePath] = list(folder.iterdir()) if folder.is_dir() else []
    return sorted(found, key=str)


def quarantine(path: StorePath) -> StorePath:
    """Move the journal entry at `path` into journal/quarantine/, where recovery never
    looks; returns where it now lies."""
    folder = path.parent / QUARANTINE
    target = folder / path.name
    if isinstance(path, Path) and isinstance(target, Path):
        folder.mkdir(exist_ok=True)
        path.replace(target)
        return target
    write_atomic(target, path.read_bytes())  # S3: a copy, then the original goes
    path.unlink(missing_ok=True)
    return target


def read_journal(path: StorePath) -> dict[str, Any]:
    """A journal entry in the current form (older ingest journals are translated), checked
    to be one the store could have written: a `journal-corrupt` StoreDamageError when it does
    not read, `journal-invalid` when it names anything outside the store or not of the kind
    it claims (an object that is not a sha256, a table that is not one of the store's, a key
    that is not a column name)."""
    try:
        raw = read_small(path)
    except FileNotFoundError:
        raise  # its transaction finished meanwhile: nothing to read, nothing wrong
    except (OSError, ValueError) as exc:
        raise StoreDamageError.of(_unreadable(path, exc)) from exc
    try:
        entry = json.loads(raw)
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
    except (UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise StoreDamageError.of(_unreadable(path, exc)) from exc
    problem = _entry_problem(path, entry)
    if problem is not None:
        raise StoreDamageError.of(invalid(path, problem))
    return entry


def _unreadable(path: StorePath, exc: BaseException) -> Fault:
    return Fault(
        "journal-corrupt",
        path,
        f"a journal entry that does not read ({exc}); a writer may have been cut off "
        "mid-commit: check with `terrainlog store verify`, then remove the file",
    )


def invalid(path: StorePath, problem: str) -> Fault:
    """The fault of a journal entry the store did not write (or not for what it names)."""
    return Fault(
        "journal-invalid",
        path,
        f"a journal entry the store cannot have written: {problem}; it is never applied "
        "(moved to journal/quarantine/): look at it, then remove it",
    )


def quarantine_fault(path: StorePath) -> Fault:
    """The fault of an entry lying in journal/quarantine/."""
    return Fault(
        "journal-quarantined",
        path,
        "a journal entry set aside unapplied (it named things outside the store or not its "
        "own transaction's); look at it, then remove it",
    )


def _entry_problem(path: StorePath, entry: dict[str, Any]) -> str | None:
    """Why `entry` (read from `path`) is not one of the store's own journal entries, or None."""
    root = path.parent.parent
    if entry.get("format") not in (1, JOURNAL_FORMAT):
        return f"format {entry.get('format')!r}"
    if entry["format"] == JOURNAL_FORMAT:
        txn = entry.get("txn")
        if not isinstance(txn, str) or not _TXN.fullmatch(txn) or path.name != f"{txn}.json":
            return f"transaction id {txn!r} is not the file's name ({path.name})"
        if not isinstance(entry.get("description"), str):
            return "no description"
    for sha in entry["placed"]:
        if not isinstance(sha, str) or not _SHA256.fullmatch(sha):
            return f"placed object {str(sha)[:80]!r} is not a sha256 (objects are named by one)"
    if not isinstance(entry["appends"], list):
        return "its appends are not a list"
    for step in entry["appends"]:
        table, key, values = step.get("table"), step.get("key"), step.get("values")
        try:
            folder = confined(root, table, top=("tables",))
        except ValueError as exc:
            return f"append to {str(table)[:80]!r}: {exc}"
        if not isinstance(table, str) or not _TABLE.fullmatch(table):
            return f"append to {table[:80]!r}, which is not one of the store's tables"
        if folder.exists() and not folder.is_dir():
            return f"append to {table!r}, which is not a table folder"
        if not isinstance(key, str) or not _COLUMN.fullmatch(key):
            return f"key {str(key)[:80]!r} of {table} is not a column name"
        if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
            return f"the keys of {table} are not a list of strings"
    return None


def recover_journal(store: Store, path: StorePath) -> str:
    """Finish or undo the transaction of the journal at `path` (the caller holds the lock);
    returns "forward" or "back".

    An entry is only rolled back as far as the store's own record bears it out: every row
    it would delete must have been added by a commit tagged with its transaction (the keys
    of a transaction are new to their table when it commits, so none of them was there
    before), no commit of the transaction may add keys the entry does not name, and none may
    say the transaction's last step landed. An entry that fails is `journal-invalid`: it is
    left unapplied (the caller quarantines it)."""
    entry, evidence = _plan(store, path)
    appends = entry["appends"]
    done = evidence is None
    if evidence is not None:
        for step, (present, _tagged, _last) in reversed(list(zip(appends, evidence, strict=True))):
            _undo(store, step, entry, present)
        referenced = store.referenced_objects()
        for sha in entry["placed"]:
            if sha not in referenced:
                store.objects.remove(sha)
    path.unlink()
    return "forward" if done else "back"


def journal_fault(store: Store, path: StorePath) -> Fault | None:
    """What recovery would refuse in the journal entry at `path` (`journal-corrupt`,
    `journal-invalid`), found without applying anything (for `store verify`); None when
    recovery could finish or undo it."""
    try:
        _plan(store, path)
    except FileNotFoundError:
        return None  # finished meanwhile
    except StoreDamageError as exc:
        if exc.code.startswith("journal-"):
            return Fault(exc.code, exc.path, exc.problem)
    return None  # (a damaged table it names: the table's own checks report that)


Evidence = list[tuple[set[str], set[str], bool]]


def _plan(store: Store, path: StorePath) -> tuple[dict[str, Any], Evidence | None]:
    """The entry at `path` and, when its transaction did not land, the evidence its
    roll-back rests on, checked (a `journal-invalid` StoreDamageError when the tables do
    not bear it out); None for a transaction that landed (roll forward)."""
    entry = read_journal(path)
    appends = entry["appends"]
    if appends and _landed(store, appends[-1]):
        return entry, None
    evidence = [_evidence(store, step, entry) for step in appends]
    problem = _rollback_problem(entry, evidence)
    if problem is not None:
        raise StoreDamageError.of(invalid(path, problem))
    return entry, evidence


def _landed(store: Store, step: dict[str, Any]) -> bool:
    wanted = {str(v) for v in step["values"]}
    return wanted <= key_values(store.root / step["table"], step["key"])


def _evidence(
    store: Store, step: dict[str, Any], entry: dict[str, Any]
) -> tuple[set[str], set[str], bool]:
    """For one append of `entry`: its keys present in the table, the keys the commits tagged
    with the entry's transaction added, and whether one of them says it was the last step."""
    path = store.root / step["table"]
    present = {str(v) for v in step["values"]} & key_values(path, step["key"])
    tagged, last = _tagged_keys(path, str(entry["txn"]), step["key"]) if present else (set(), False)
    return present, tagged, last


def _rollback_problem(entry: dict[str, Any], evidence: Evidence) -> str | None:
    for step, (present, tagged, last) in zip(entry["appends"], evidence, strict=True):
        foreign = present - tagged
        if foreign:
            return (
                f"{step['table']} holds {len(foreign)} of the rows it would delete "
                f"({step['key']} {sorted(foreign)[0]}), yet no commit of transaction "
                f"{entry['txn']} added them"
            )
        if tagged - {str(v) for v in step["values"]}:
            return f"transaction {entry['txn']} added rows to {step['table']} it does not name"
        if last:
            return f"the commits of transaction {entry['txn']} say its last step landed"
    return None


def _tagged_keys(table: StorePath, txn: str, key: str) -> tuple[set[str], bool]:
    """The values of `key` in the data files added by commits of `table` tagged with
    transaction `txn` (`terrainlog.txn` `<txn>/<step>/<steps>`, or `<txn>` alone from
    before steps were tagged), and whether one of those commits was the transaction's last
    step."""
    log = table / "_delta_log"
    keys: set[str] = set()
    last = False
    commits: list[StorePath] = list(log.glob("*.json")) if log.is_dir() else []
    for commit in sorted(commits, key=str):
        try:
            lines = [json.loads(line) for line in commit.read_text().splitlines() if line.strip()]
        except (OSError, UnicodeDecodeError, ValueError):
            continue  # a damaged commit: the table's own checks name it
        infos = [a["commitInfo"] for a in lines if isinstance(a, dict) and "commitInfo" in a]
        info: Any = infos[0] if infos else {}
        tag = str(info.get("terrainlog.txn", "")) if isinstance(info, dict) else ""
        name, _, steps = tag.partition("/")
        if name != txn:
            continue
        step, _, count = steps.partition("/")
        last = last or (bool(step) and step == count)
        for action in lines:
            add = action.get("add") if isinstance(action, dict) else None
            if isinstance(add, dict) and isinstance(add.get("path"), str):
                try:
                    keys |= _file_values(confined(table, unquote(add["path"])), key)
                except ValueError:
                    continue
    return keys, last


def _file_values(path: StorePath, column: str) -> set[str]:
    """The values of `column` in one data file (none where it does not read or lacks it)."""
    import pyarrow.parquet as pq

    try:
        parquet = pq.ParquetFile(parquet_input(path))
        if column not in parquet.schema_arrow.names:
            return set()
        values = parquet.read(columns=[column]).column(column).to_pylist()
    except Exception:  # a damaged or missing data file: the table's own checks name it
        return set()
    return {str(v) for v in values if v is not None}


def _undo(store: Store, step: dict[str, Any], entry: dict[str, Any], present: set[str]) -> None:
    path = store.root / step["table"]
    note = f"roll back {entry['description']} ({entry['txn']})"
    if present:
        Table(path, pa.schema([])).delete(step["key"], sorted(present), note)
    if entry["format"] == 1 and step["table"] == "tables/logs":
        store.drop_segments_of([str(v) for v in step["values"]], note)


def write_synced(path: StorePath, data: dict[str, Any]) -> None:
    """Write JSON so that `path` holds all of it or does not exist."""
    write_atomic(path, json.dumps(data).encode())
