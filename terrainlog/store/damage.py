"""Damage to a store, named: faults (for `store verify`) and the error every other command raises.

Delta Lake readers trust the transaction log: an emptied commit file reads as a commit that
added nothing, a deleted newest commit as an older table, and both return fewer rows without
an error. `scan_table` reads the log itself and checks it against the data files:

- `table-commit-missing`: a version between the first and the newest is gone, or the newest
  versions are (the table's head mark, `_terrainlog_head`, names a later version than the log
  holds; every commit terrainlog makes moves the mark);
- `table-commit-corrupt`: a commit file that is empty, is not JSON lines, or holds no action;
- `table-checkpoint-corrupt`: a checkpoint parquet that does not read;
- `table-file-missing` / `table-file-corrupt`: a data file a version names is gone, or has
  another size than its commit says (and, when `deep`, does not read as parquet or holds
  another row count than its commit's statistics).

Cheap checks (`deep=False`) read only the commits after the newest checkpoint, cached per
process, and stat the live data files: `Store.open` runs them on every table.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from terrainlog.errors import StoreError
from terrainlog.store.expiry import Expired, read_expired
from terrainlog.store.files import BucketPath, StorePath, read_small, write_atomic

__all__ = [
    "HEAD_MARK",
    "Fault",
    "StoreDamageError",
    "TableScan",
    "note_head",
    "parquet_input",
    "probe_newest",
    "raise_first",
    "read_head",
    "scan_newest",
    "scan_since",
    "scan_table",
]

HEAD_MARK = "_terrainlog_head"
LAST_CHECKPOINT = "_last_checkpoint"
SEAL = "_terrainlog_seal"  # {"version": N, "commit_sha256": …}: the mark's second copy
MARK = re.compile(rb"\d{1,19}\n?")
SHA256 = re.compile(r"[0-9a-f]{64}")
IN_FLIGHT_S = 120.0  # data files without a commit younger than this: a first write in flight
COMMIT = re.compile(r"^(\d{20})\.json$")
CHECKPOINT = re.compile(r"^(\d{20})\.checkpoint\.parquet$")
ACTIONS = {
    "commitInfo",
    "protocol",
    "metaData",
    "add",
    "remove",
    "txn",
    "cdc",
    "domainMetadata",
    "checkpointMetadata",
    "sidecar",
}
VERIFY_HINT = "run `terrainlog store verify` to list every fault"


class Fault(str):
    """One fault of a store: `code: message`, with the code, the file it concerns and the
    message apart (`line` gives all three, the file relative to the store)."""

    code: str
    path: str
    message: str

    def __new__(cls, code: str, path: str | StorePath, message: str) -> Fault:
        self = super().__new__(cls, f"{code}: {message}")
        self.code = code
        self.path = str(path)
        self.message = message
        return self

    def line(self, root: str | StorePath | None = None) -> str:
        if isinstance(root, BucketPath) or str(root or "").startswith("s3://"):
            prefix = str(root).rstrip("/") + "/"
            shown = self.path[len(prefix) :] if self.path.startswith(prefix) else self.path
            return f"{self.code}: {shown}: {self.message}"
        path = Path(self.path)
        if root is not None and path.is_relative_to(root):
            path = path.relative_to(root)
        return f"{self.code}: {path}: {self.message}"


class StoreDamageError(StoreError):
    """The store's files are damaged: names the file, the fault and how to see them all."""

    def __init__(self, code: str, path: str | StorePath, problem: str) -> None:
        self.code = code
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem} ({code}); {VERIFY_HINT}")

    @classmethod
    def of(cls, fault: Fault) -> StoreDamageError:
        return cls(fault.code, fault.path, fault.message)


def raise_first(faults: Iterable[Fault]) -> None:
    for fault in faults:
        raise StoreDamageError.of(fault)


@dataclass
class TableScan:
    """What scanning one table's log found."""

    faults: list[Fault] = field(default_factory=list)
    newest: int | None = None
    live: dict[str, int | None] = field(default_factory=dict)  # data file -> size
    records: dict[str, int | None] = field(default_factory=dict)  # data file -> row count
    history: set[str] = field(default_factory=set)  # every data file any version named
    deletion_vectors: bool = False  # a live file has rows hidden by a deletion vector
    vacuumed: set[str] = field(default_factory=set)  # removed before a vacuum: may be gone


@dataclass(frozen=True)
class _Commit:
    adds: list[tuple[str, int | None, int | None]]  # path, size, numRecords
    removes: list[str]
    problem: str | None
    vectors: frozenset[str] = frozenset()  # added files that carry a deletion vector
    vacuum: bool = False  # a vacuum's end: files removed before it may be gone


_COMMITS: dict[tuple[str, int, int | str], _Commit] = {}


def read_head(table: StorePath) -> int | None:
    """The newest version terrainlog committed to `table`, or None when it never noted one
    (or the mark is not what the store writes: `scan_table` names that)."""
    try:
        text = read_small(table / HEAD_MARK, 64)
    except (OSError, ValueError):
        return None
    return int(text) if MARK.fullmatch(text) else None


def note_head(table: StorePath, version: int) -> None:
    """Record that `table` reached `version` (never moves the mark back), in the head mark
    and in its seal (`_terrainlog_seal`: the version and the sha256 of its commit file)."""
    current = read_head(table)
    if current is not None and current >= version:
        return
    _put(table, HEAD_MARK, f"{version}\n".encode())
    try:
        commit = (table / "_delta_log" / f"{version:020d}.json").read_bytes()
    except OSError:
        return  # not a commit file of this table (a checkpoint-only log): no seal
    seal = {"version": version, "commit_sha256": hashlib.sha256(commit).hexdigest()}
    _put(table, SEAL, json.dumps(seal).encode())


def _put(table: StorePath, name: str, data: bytes) -> None:
    if isinstance(table, BucketPath):
        write_atomic(table / name, data)
        return
    tmp = table / f"{name}.{os.getpid()}.{threading.get_ident()}.tmp"
    try:
        tmp.write_bytes(data)
        tmp.replace(table / name)
    except OSError:
        tmp.unlink(missing_ok=True)


def _head_faults(table: StorePath, log: StorePath) -> tuple[list[Fault], int | None]:
    """The head mark and the seal as a store wrote them, or a `table-head-corrupt` fault for
    each that is not; (faults, the sealed version) for `scan_table`'s checks."""
    faults: list[Fault] = []
    try:
        text = read_small(table / HEAD_MARK, 64)
        if not MARK.fullmatch(text):
            faults.append(
                Fault(
                    "table-head-corrupt",
                    table / HEAD_MARK,
                    f"the head mark is not a version number ({text[:40]!r})",
                )
            )
    except FileNotFoundError:
        pass
    except (OSError, ValueError) as exc:
        faults.append(Fault("table-head-corrupt", table / HEAD_MARK, f"does not read: {exc}"))
    sealed: int | None = None
    try:
        raw = json.loads(read_small(table / SEAL, 4096))
        sealed, digest = raw["version"], raw["commit_sha256"]
        if not isinstance(sealed, int) or sealed < 0 or not SHA256.fullmatch(str(digest)):
            raise ValueError("not a version and a sha256")
    except FileNotFoundError:
        return faults, None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        faults.append(
            Fault("table-head-corrupt", table / SEAL, f"the head seal does not read ({exc})")
        )
        return faults, None
    commit = log / f"{sealed:020d}.json"
    try:
        actual = _digest(commit)
    except FileNotFoundError:
        return faults, sealed  # gone: the version checks below name it
    except OSError as exc:
        faults.append(Fault("table-commit-corrupt", commit, f"cannot read: {exc}"))
        return faults, sealed
    if actual == digest:
        return faults, sealed
    problem = _read_commit(commit).problem
    if problem is not None:  # emptied or garbled since it was sealed: named as such
        faults.append(Fault("table-commit-corrupt", commit, problem))
    else:
        faults.append(
            Fault(
                "table-head-mismatch",
                commit,
                f"version {sealed} is not the commit that was made (its sha256 is not the "
                "one the head seal recorded): it was replaced",
            )
        )
    return faults, sealed


_DIGESTS: dict[tuple[str, int, int | str], str] = {}


def _digest(path: StorePath) -> str:
    """The sha256 of a commit file, cached per process by its size and time (or ETag)."""
    stat = path.stat()
    key = (str(path), stat.st_size, getattr(stat, "etag", stat.st_mtime_ns))
    if key not in _DIGESTS:
        _DIGESTS[key] = hashlib.sha256(read_small(path)).hexdigest()
    return _DIGESTS[key]


def scan_newest(table: StorePath) -> int | None:
    """The newest version the table's log lists (None without commits)."""
    try:
        names = [p.name for p in (table / "_delta_log").iterdir()]
    except OSError:
        return None
    versions = [int(m[1]) for n in names if (m := COMMIT.match(n) or CHECKPOINT.match(n))]
    return max(versions, default=None)


def commit_file(table: StorePath, version: int) -> StorePath:
    """Where version `version` of the table at `table` has its commit."""
    return table / "_delta_log" / f"{version:020d}.json"


def probe_newest(table: StorePath, known: int) -> int:
    """The newest version of a table whose version `known` is there, found by looking for
    the commit files after it one by one (a stat, or on S3 a HEAD, each; no listing)."""
    version = known
    while commit_file(table, version + 1).is_file():
        version += 1
    return version


def last_checkpoint(table: StorePath) -> int | None:
    """The version of the newest checkpoint `_delta_log/_last_checkpoint` names (None where
    it names none or does not read)."""
    try:
        version = json.loads((table / "_delta_log" / LAST_CHECKPOINT).read_text()).get("version")
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        return None
    return version if isinstance(version, int) and version >= 0 else None


def _probed_log(
    table: StorePath, head: int | None, upto: int | None
) -> dict[str, StorePath] | None:
    """The log's files a cheap scan needs, without listing the log: the newest checkpoint
    (by `_last_checkpoint`) and the commits after it, looked for one by one up to where
    they end. None where that may not be the whole story (no head mark, no checkpoint
    named, its file absent, a read of a version before it, or the commits end before the
    head mark): the caller lists the log then, which names the fault exactly."""
    base = last_checkpoint(table) if head is not None else None
    if head is None or base is None or (upto is not None and upto < base):
        return None
    checkpoint = table / "_delta_log" / f"{base:020d}.checkpoint.parquet"
    if not checkpoint.is_file():
        return None
    newest = probe_newest(table, base)
    if newest < head:
        return None
    entries = {checkpoint.name: checkpoint}
    for version in range(base + 1, newest + 1):
        path = commit_file(table, version)
        entries[path.name] = path
    return entries


def scan_table(table: StorePath, *, deep: bool = False, upto: int | None = None) -> TableScan:
    """Check the log of the Delta table at `table` against its data files (see the module).

    Where `_last_checkpoint` names a checkpoint, the cheap scan does not list the log: it
    reads the commits after that checkpoint, looked for one by one (`_probed_log`)."""
    scan = TableScan()
    head = read_head(table)  # before the listing: a mark is only moved after its commit lands
    log = table / "_delta_log"
    scan.faults, sealed = _head_faults(table, log)
    head = max((v for v in (head, sealed) if v is not None), default=None)
    probed = None if deep else _probed_log(table, head, upto)
    try:
        entries: dict[str, StorePath] = probed or {p.name: p for p in log.iterdir()}
        names = list(entries)
    except FileNotFoundError:
        entries = {}
        names = []
    except OSError as exc:
        scan.faults.append(Fault("table-commit-missing", log, f"cannot list the log: {exc}"))
        return scan
    commits = {int(m[1]): n for n in names if (m := COMMIT.match(n))}
    checkpoints = sorted(int(m[1]) for n in names if (m := CHECKPOINT.match(n)))
    known = set(commits) | set(checkpoints)
    if not known:
        orphans: list[StorePath] = list(table.glob("*.parquet"))
        if head is not None:
            scan.faults.append(
                Fault("table-commit-missing", log, f"no commits, yet version {head} was written")
            )
        elif orphans and _age(orphans) > IN_FLIGHT_S:
            # Data files are written before their commit: young ones without a commit are a
            # table's first write in flight, not damage; old ones are a log that is gone
            # (or a first write whose writer died: orphans to clean up).
            scan.faults.append(
                Fault(
                    "table-commit-missing",
                    log,
                    f"no commits, yet {len(orphans)} data files remain, the oldest written "
                    f"{_age(orphans):.0f} s ago (the log is gone, or the writer of the "
                    "table's first commit died)",
                )
            )
        return scan
    scan.newest = max(known)
    if head is not None and scan.newest < head:
        scan.faults.append(
            Fault(
                "table-commit-missing",
                log / f"{scan.newest + 1:020d}.json",
                f"the log ends at version {scan.newest}, yet version {head} was committed "
                f"(commits {scan.newest + 1}..{head} are gone"
                + (", and the head mark was moved back)" if head == sealed else ")"),
            )
        )
    last = scan.newest if upto is None else min(upto, scan.newest)
    base = None if deep else max((c for c in checkpoints if c <= last), default=None)
    expired = read_expired(table)
    if expired is not None and deep and expired.before <= last:
        # store/expiry.py removed the commits before `before` (but the pinned versions'
        # checkpoints): the whole check starts from the checkpoint there.
        base = expired.before
        _check_pinned(log, expired, checkpoints, scan)
        if base not in checkpoints:
            scan.faults.append(
                Fault(
                    "table-checkpoint-corrupt",
                    log / f"{base:020d}.checkpoint.parquet",
                    f"the checkpoint at version {base}, where the expired log ends, is gone",
                )
            )
            return scan
    first = 0 if base is None else base + 1
    vectors: set[str] = set()
    removed: set[str] = set()  # files removed from the live set since the last vacuum
    if base is not None:
        vectors = _load_checkpoint(log / f"{base:020d}.checkpoint.parquet", scan)
    for version in range(first, last + 1):
        name = commits.get(version)
        if name is None:
            scan.faults.append(
                Fault(
                    "table-commit-missing",
                    log / f"{version:020d}.json",
                    f"version {version} of {table.name} is missing",
                )
            )
            continue
        commit = _read_commit(entries.get(name) or log / name)
        if commit.problem is not None:
            fault = Fault("table-commit-corrupt", log / name, commit.problem)
            if not any(f.code == fault.code and f.path == fault.path for f in scan.faults):
                scan.faults.append(fault)  # (the seal's check may have named it already)
            continue
        for path in commit.removes:  # first: a file given a deletion vector is both
            scan.live.pop(path, None)
            vectors.discard(path)
            removed.add(path)
        for path, size, records in commit.adds:
            scan.live[path] = size
            scan.records[path] = records
            scan.history.add(path)
            removed.discard(path)
        vectors |= commit.vectors
        if commit.vacuum:  # store/maintenance.py: what no kept version named was removed
            scan.vacuumed |= removed
            removed = set()
    scan.deletion_vectors = bool(vectors)
    _check_files(table, scan, deep)
    return scan


def _check_pinned(
    log: StorePath, expired: Expired, checkpoints: list[int], scan: TableScan
) -> None:
    """The checkpoint of every pinned version before the expired part's end reads, and the
    data files it names count as files of an older version (they must be there)."""
    for version in sorted(expired.pinned):
        path = log / f"{version:020d}.checkpoint.parquet"
        if version not in checkpoints:
            scan.faults.append(
                Fault(
                    "table-checkpoint-corrupt",
                    path,
                    f"version {version} is pinned, its older commits expired, and its "
                    "checkpoint is gone (that version no longer reads)",
                )
            )
            continue
        pinned = TableScan()
        _load_checkpoint(path, pinned)
        scan.faults += pinned.faults
        scan.history |= set(pinned.live)


def scan_since(table: StorePath, previous: TableScan) -> TableScan:
    """The cheap scan of the newest version, brought up from `previous`, a clean cheap scan
    of the same table at an earlier moment: only the commits after `previous.newest` are
    looked for (one by one, no listing) and read, and only the data files they add are
    sized. Anything in doubt (faults before, a damaged head mark or seal, the previous
    newest commit gone, the commits ending before the head mark, a garbled commit, a
    deletion vector) makes it a whole `scan_table`, which names the fault. `previous` is
    taken over: its file maps are extended in place."""
    known = previous.newest
    if previous.faults or known is None or previous.deletion_vectors:
        return scan_table(table)
    head = read_head(table)  # before looking for commits, as in scan_table
    faults, sealed = _head_faults(table, table / "_delta_log")
    head = max((v for v in (head, sealed) if v is not None), default=None)
    if faults or not commit_file(table, known).is_file():
        return scan_table(table)
    newest = probe_newest(table, known)
    if head is not None and newest < head:
        return scan_table(table)
    scan = TableScan(
        newest=newest, live=previous.live, records=previous.records, history=previous.history
    )
    added: dict[str, int | None] = {}
    for version in range(known + 1, newest + 1):
        commit = _read_commit(commit_file(table, version))
        if commit.problem is not None or commit.vectors:
            return scan_table(table)
        for path in commit.removes:
            scan.live.pop(path, None)
            added.pop(path, None)
        for path, size, records in commit.adds:
            scan.live[path] = added[path] = size
            scan.records[path] = records
            scan.history.add(path)
    for name, size in sorted(added.items()):
        try:
            actual = (table / name).stat().st_size
        except FileNotFoundError:
            scan.faults.append(
                Fault("table-file-missing", table / name, "a data file the table names is gone")
            )
            continue
        except OSError as exc:
            scan.faults.append(Fault("table-file-missing", table / name, f"cannot read: {exc}"))
            continue
        if size is not None and actual != size:
            scan.faults.append(
                Fault("table-file-corrupt", table / name, f"{actual} bytes, its commit says {size}")
            )
    return scan


def _age(files: list[StorePath]) -> float:
    """Seconds since the oldest of `files` was written."""
    try:
        oldest = min(f.stat().st_mtime_ns for f in files)
    except OSError:
        return 0.0
    return max(0.0, time.time() - oldest / 1e9)


def _read_commit(path: StorePath) -> _Commit:
    try:
        stat = path.stat()
    except OSError as exc:
        return _Commit([], [], f"cannot read: {exc}")
    key = (str(path), stat.st_size, getattr(stat, "etag", stat.st_mtime_ns))
    hit = _COMMITS.get(key)
    if hit is None:
        hit = _COMMITS[key] = _parse_commit(path)
    return hit


def _parse_commit(path: StorePath) -> _Commit:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        return _Commit([], [], f"cannot read: {exc}")
    adds: list[tuple[str, int | None, int | None]] = []
    removes: list[str] = []
    vectors: set[str] = set()
    vacuum = False
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        return _Commit([], [], "the commit file is empty (its rows would silently vanish)")
    for number, line in enumerate(lines, 1):
        try:
            action = json.loads(line)
        except json.JSONDecodeError as exc:
            return _Commit([], [], f"line {number} is not JSON ({exc.msg})")
        if not isinstance(action, dict) or len(action) != 1 or not set(action) <= ACTIONS:
            return _Commit([], [], f"line {number} is not a Delta action")
        kind, body = next(iter(action.items()))
        if kind in ("add", "remove") and not (isinstance(body, dict) and "path" in body):
            return _Commit([], [], f"line {number}: {kind} without a path")
        if kind == "add":
            adds.append((unquote(body["path"]), _int(body.get("size")), _records(body)))
            if body.get("deletionVector"):
                vectors.add(unquote(body["path"]))
        elif kind == "remove":
            removes.append(unquote(body["path"]))
        elif kind == "commitInfo" and isinstance(body, dict):
            vacuum = vacuum or body.get("operation") == "VACUUM END"
    return _Commit(adds, removes, None, frozenset(vectors), vacuum)


def _records(add: dict[str, Any]) -> int | None:
    try:
        return _int(json.loads(add.get("stats") or "{}").get("numRecords"))
    except (json.JSONDecodeError, AttributeError):
        return None


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) else None


def _load_checkpoint(path: StorePath, scan: TableScan) -> set[str]:
    """Take the live files of a checkpoint into `scan`; returns those with a deletion
    vector."""
    try:
        adds = _checkpoint_adds(path)
    except Exception as exc:  # any failure to read it is the fault
        scan.faults.append(Fault("table-checkpoint-corrupt", path, f"does not read: {exc}"))
        return set()
    for name, size, _vector, records in adds:
        scan.live[name] = size
        scan.records[name] = records
        scan.history.add(name)
    return {name for name, _size, vector, _records in adds if vector}


_CHECKPOINTS: dict[tuple[str, int, int | str], list[tuple[str, int | None, bool, int | None]]] = {}


def _checkpoint_adds(path: StorePath) -> list[tuple[str, int | None, bool, int | None]]:
    """(data file, size, has a deletion vector, row count from its statistics) of every add
    action of a checkpoint, cached per process."""
    import pyarrow.parquet as pq

    stat = path.stat()
    key = (str(path), stat.st_size, getattr(stat, "etag", stat.st_mtime_ns))
    if key not in _CHECKPOINTS:
        # ParquetFile, not read_table: the latter imports pyarrow.dataset (0.3 s).
        parquet = pq.ParquetFile(parquet_input(path))
        adds = parquet.read(columns=["add"]).column("add").to_pylist()
        _CHECKPOINTS[key] = [
            (unquote(a["path"]), _int(a.get("size")), bool(a.get("deletionVector")), _records(a))
            for a in adds
            if a and a.get("path")
        ]
    return _CHECKPOINTS[key]


def _check_files(table: StorePath, scan: TableScan, deep: bool) -> None:
    listed = _listed_sizes(table, [*scan.live, *(scan.history if deep else ())])
    for name, size in sorted(scan.live.items()):
        path = table / name
        try:
            actual = path.stat().st_size if listed is None else listed[name]
        except (FileNotFoundError, KeyError):
            scan.faults.append(
                Fault("table-file-missing", path, "a data file the table names is gone")
            )
            continue
        except OSError as exc:
            scan.faults.append(Fault("table-file-missing", path, f"cannot read: {exc}"))
            continue
        if size is not None and actual != size:
            scan.faults.append(
                Fault("table-file-corrupt", path, f"{actual} bytes, its commit says {size}")
            )
        elif deep:
            _check_parquet(path, scan.records.get(name), scan)
    if deep:
        for name in sorted(scan.history - set(scan.live) - scan.vacuumed):
            if not (name in listed if listed is not None else (table / name).is_file()):
                scan.faults.append(
                    Fault(
                        "table-file-missing",
                        table / name,
                        "a data file of an older version is gone (reads at that version fail)",
                    )
                )


def _listed_sizes(table: StorePath, names: list[str]) -> dict[str, int] | None:
    """Every file of an S3 table with its size, from one listing (None for a folder, whose
    files are stat'ed one by one)."""
    if not isinstance(table, BucketPath):
        return None
    # The table's own level only (not its log, which grows by a file a commit), where every
    # data file lies in it (a table without partitions, as all of the store's are).
    files = table.iterdir() if all("/" not in n for n in names) else table.rglob("*")
    return {str(p.relative_to(table)): p.stat().st_size for p in files if p.is_file()}


def parquet_input(path: StorePath) -> Any:
    """What pyarrow opens a parquet file from: the path, or an S3 object's bytes."""
    if isinstance(path, BucketPath):
        import pyarrow as pa

        return pa.BufferReader(path.read_bytes())
    return path


def _check_parquet(path: StorePath, records: int | None, scan: TableScan) -> None:
    import pyarrow.parquet as pq

    try:
        rows = pq.ParquetFile(parquet_input(path)).read().num_rows
    except Exception as exc:  # any failure to read it is the fault
        scan.faults.append(Fault("table-file-corrupt", path, f"does not read as parquet: {exc}"))
        return
    if records is not None and rows != records:
        scan.faults.append(
            Fault("table-file-corrupt", path, f"{rows} rows, its commit says {records}")
        )
