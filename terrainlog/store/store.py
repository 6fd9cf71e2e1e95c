"""The store: content-addressed objects and Delta tables, in a folder or an S3 prefix.

Writes go through staging and a journal so that a failed or killed writer leaves nothing
behind: workers write into tmp/<txn>/; a commit is a `Store.transaction` (journal.py: under
the store lock, journal the objects and rows, place, append, forget the journal). Opening the
store checks that its files are whole (damage.py: a damaged marker, journal or table log is a
`StoreDamageError` naming the file), rolls forward or back every journal a dead writer left,
and removes staging folders whose owner is gone. Creating a store happens under the same
lock, so processes that create one at once all get the same store.

The root is a folder (`pathlib.Path`) or an S3 prefix (`files.BucketPath`, from an
`s3://bucket/prefix` URI): the same code walks both (files.py). On S3 the lock is a lease
object, staging folders are local (under `files.local_cache()`), and `object_path` returns
a local copy of the object, downloaded once and checked against its sha256.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from terrainlog.errors import StoreError
from terrainlog.store.damage import Fault, StoreDamageError, raise_first, scan_table
from terrainlog.store.files import (
    BucketPath,
    Lease,
    StorePath,
    check_bucket,
    local_cache,
    store_location,
)
from terrainlog.store.journal import (
    Transaction,
    journal_entries,
    quarantine,
    quarantine_fault,
    quarantined,
    read_journal,
    recover_journal,
    write_synced,
)
from terrainlog.store.objects import ObjectStore, hash_file, sync_filesystem
from terrainlog.store.tables import (
    LABELS_SCHEMA,
    LOGS_SCHEMA,
    RUNS_SCHEMA,
    SEGMENTS_SCHEMA,
    Table,
)

if TYPE_CHECKING:
    from terrainlog.normalized import NormalizedLog

__all__ = [
    "DEFAULT_STORE",
    "MARKER",
    "StagedLog",
    "Store",
    "read_marker",
    "segments_table",
    "source_event_id",
    "source_label_events",
]

DEFAULT_STORE = Path("terrainlog-store")
MARKER = "terrainlog-store.json"
STORE_FORMAT = 1
SKELETON = ("objects", "tables", "tmp", "journal")
CACHE_TMP_AGE_S = 600  # a columnar cache folder still being written after this was abandoned


@dataclass
class StagedLog:
    """A log ready to commit: its logs-table row and the staged files of its objects (and
    the staging folder of its own they lie in, if any, which may go once it is committed)."""

    row: dict[str, Any]
    objects: list[tuple[Path, str]] = field(default_factory=list)  # (staged file, sha256)
    # Its rows of the segments table, made where the log was read (an ingest's worker): the
    # commit only joins them (converting 10^4 dicts there cost it 0.2 s).
    segments: pa.Table = field(default_factory=SEGMENTS_SCHEMA.empty_table)
    folder: Path | None = None


class Store:
    """A store at a folder or an S3 prefix (`root`); open one with `Store.open`."""

    def __init__(self, root: StorePath) -> None:
        self.root = root
        self.objects = ObjectStore(root)
        self.logs = Table(root / "tables" / "logs", LOGS_SCHEMA)
        self.segments = Table(root / "tables" / "segments", SEGMENTS_SCHEMA)
        self.labels = Table(root / "tables" / "labels", LABELS_SCHEMA)
        self.runs = Table(root / "tables" / "runs", RUNS_SCHEMA)
        self._held = 0
        self._handle: Any = None
        self._mutex = threading.RLock()

    @property
    def remote(self) -> bool:
        """Whether the store lies in a bucket (not in a local folder)."""
        return isinstance(self.root, BucketPath)

    @property
    def local_root(self) -> Path:
        """Where this store's local files live: the folder itself, or for an S3 store a
        folder of the local cache named after the bucket and prefix."""
        if isinstance(self.root, BucketPath):
            tag = hashlib.sha256(str(self.root).encode()).hexdigest()[:16]
            return local_cache() / "stores" / f"{self.root.bucket.name}-{tag}"
        return self.root

    @staticmethod
    def exists(root: str | StorePath) -> bool:
        location = store_location(root)
        if isinstance(location, BucketPath):
            check_bucket(location)
        return (location / MARKER).is_file()

    @classmethod
    def open(cls, root: str | StorePath, *, create: bool = False, check: bool = True) -> Store:
        """Open (or, with `create`, make) the store at `root` (a folder or an s3:// URI),
        recovering what dead writers left. `check` (the default) refuses a damaged store
        with one `StoreDamageError`; `store verify` opens with check=False to list every
        fault instead."""
        root = store_location(root)
        if isinstance(root, BucketPath):
            check_bucket(root)
        if create and not (root / MARKER).is_file():
            _create(root)
        read_marker(root)
        store = cls(root)
        if check:
            store.check()
        store.recover(strict=check)
        return store

    def check(self) -> None:
        """Raise `StoreDamageError` for the first fault the cheap checks see: a corrupt
        journal entry, one the store cannot have written (moved to journal/quarantine/
        first, so that it is never applied) or one quarantined before, a table folder that
        leads outside the store, a table whose log lost or garbled a commit or whose data
        files are gone or resized."""
        for journal in journal_entries(self.root):
            try:
                read_journal(journal)
            except FileNotFoundError:
                continue  # a writer's transaction finished since the listing
            except StoreDamageError as exc:
                if exc.code == "journal-invalid":
                    with self.lock():
                        if journal.exists():
                            quarantine(journal)
                raise
        for entry in quarantined(self.root):
            raise StoreDamageError.of(quarantine_fault(entry))
        raise_first(self.outside_faults())
        for table in self.table_paths():
            raise_first(scan_table(table).faults)

    def outside_faults(self) -> list[Fault]:
        """`path-outside` faults of the store's own folders (its tables, objects, journal,
        staging and caches) where one is a symbolic link: a write or a removal through it
        would land outside the store."""
        if not isinstance(self.root, Path):
            return []  # S3 keys are names, not links
        folders = [self.root / name for name in (*SKELETON, "cache", "ui")]
        folders += [self.root / "objects" / "sha256", self.root / "cache" / "columnar"]
        tables = self.root / "tables"
        if tables.is_dir() and not tables.is_symlink():
            folders += list(tables.iterdir())
        return [
            Fault(
                "path-outside",
                folder,
                f"a symbolic link (to {folder.readlink()}) where the store keeps its own "
                "folder: it would lead reads and writes outside the store",
            )
            for folder in folders
            if folder.is_symlink()
        ]

    def table_paths(self) -> list[StorePath]:
        """Every table folder of the store (the store's own and those other modules add)."""
        tables = self.root / "tables"
        if isinstance(tables, BucketPath):
            return sorted((p for p in tables.iterdir() if p.is_dir()), key=str)
        if not tables.is_dir() or tables.is_symlink():
            return []
        return sorted(p for p in tables.iterdir() if p.is_dir() and not p.is_symlink())

    @contextmanager
    def lock(self) -> Iterator[None]:
        """The store-wide writer lock (an flock, released if the process dies; on S3 a
        lease that lapses when its holder dies); re-entrant within one Store, and
        exclusive between threads as between processes."""
        with self._mutex:
            if self._held == 0:
                self._handle = _take_lock(self.root)
            self._held += 1
            try:
                yield
            finally:
                self._held -= 1
                if self._held == 0:
                    handle, self._handle = self._handle, None
                    _drop_lock(handle)

    def sync(self) -> None:
        """Make the store's writes so far durable (one syncfs; nothing to do on S3, where a
        PUT is durable once it returns)."""
        if isinstance(self.root, Path):
            sync_filesystem(self.root)

    def transaction(self, description: str) -> Transaction:
        """A multi-step write that a kill leaves as before or as after (see journal.py):

        with store.transaction("train") as tx:
            sha = tx.place_object(staged_model)
            tx.append(store.runs, [row_naming(sha)])
        """
        return Transaction(self, description)

    @contextmanager
    def staging(self) -> Iterator[Path]:
        """A private staging folder, removed on exit; its flock marks it as in use. Always a
        local folder (for an S3 store, in the local cache)."""
        folder = self.local_root / "tmp" / uuid.uuid4().hex
        folder.mkdir(parents=True)
        with (folder / ".owner").open("w") as owner:
            fcntl.flock(owner, fcntl.LOCK_EX)
            try:
                yield folder
            finally:
                shutil.rmtree(folder, ignore_errors=True)

    def recover(self, *, strict: bool = True) -> None:
        """Undo what a killed writer left: stale staging folders and unfinished commits. A
        journal entry that does not read is an error, or, unless `strict`, left for
        `store verify` to report; one the store cannot have written, or whose roll-back the
        tables do not bear out, is moved to journal/quarantine/ unapplied (and an error
        when `strict`)."""
        with self.lock():
            staging = self.local_root / "tmp"
            for folder in staging.iterdir() if staging.is_dir() else []:
                if folder.is_symlink():  # not a writer's: never followed, only removed
                    folder.unlink()
                elif _abandoned(folder):
                    shutil.rmtree(folder, ignore_errors=True)
            for torn in self.columnar_root.glob(".*.tmp"):
                if time.time() - torn.stat().st_mtime > CACHE_TMP_AGE_S:  # a dead builder's
                    shutil.rmtree(torn, ignore_errors=True)
            for partial in (self.root / "journal").glob("*.tmp"):
                partial.unlink(missing_ok=True)  # never renamed into place: nothing happened
            for journal in journal_entries(self.root):
                try:
                    recover_journal(self, journal)
                except FileNotFoundError:
                    continue  # removed since the listing (by its own writer, in this process)
                except StoreDamageError as exc:
                    if exc.code == "journal-invalid" and journal.exists():
                        quarantine(journal)  # never applied, by this or any later open
                    if strict:
                        raise

    def object_path(self, sha256: str, what: str, size: int | None = None) -> Path:
        """The local path of object `sha256` (`what` names it in errors: "the model of run
        3f2a"), checked to be there (and to have `size` bytes when given). For an S3 store,
        a copy in the local cache, downloaded on first use and checked against its hash."""
        path = self.objects.path_of(sha256)
        cached = self.objects.cached(sha256)
        try:
            actual = (cached or path).stat().st_size
        except FileNotFoundError:
            raise StoreDamageError.of(Fault("object-missing", path, f"{what} is missing")) from None
        if size is not None and actual != size:
            raise StoreDamageError.of(
                Fault("object-mismatch", path, f"{what} has {actual} bytes, its row says {size}")
            )
        return cached or self.objects.fetch(sha256)

    def log_object(self, row: dict[str, Any]) -> Path:
        """The normalised file of a logs-table row (or of a row with its log id and object
        sha256), checked to be there, and to have its size where the row gives one."""
        name = f"the normalised file of log {row['log_id']} ({_log_name(row)})"
        return self.object_path(row["object_sha256"], name, row.get("object_bytes"))

    def cache_folder(self, sha256: str) -> Path:
        """Where the columnar cache of object `sha256` lies (normalized/cache.py)."""
        return self.columnar_root / sha256

    @property
    def columnar_root(self) -> Path:
        """The folder of the columnar caches (derived, local: for an S3 store, shared by
        every S3 store, since a cache belongs to an object's sha256)."""
        if self.remote:
            return local_cache() / "columnar"
        return self.local_root / "cache" / "columnar"

    def open_log(self, row: dict[str, Any], *, columnar: bool = False) -> NormalizedLog:
        """The normalised log of a logs-table row, opened, after checking that it is that
        log: its size, and the log id in its metadata. `columnar`: reads come from the
        object's columnar cache, built on the first read (for training loads)."""
        from terrainlog.errors import SourceError
        from terrainlog.normalized import NormalizedLog
        from terrainlog.normalized.format import META_LOG

        path = self.log_object(row)
        sha = row["object_sha256"]
        log = NormalizedLog(path, columnar=(self.cache_folder(sha), sha) if columnar else None)
        try:
            found = log.metadata.get(META_LOG, {}).get("log_id")
        except SourceError as exc:
            log.close()
            raise StoreDamageError.of(Fault("object-corrupt", path, exc.problem)) from exc
        if found != row["log_id"]:
            log.close()
            raise StoreDamageError.of(
                Fault(
                    "object-mismatch",
                    path,
                    f"holds log {found}, not log {row['log_id']} ({_log_name(row)}) "
                    "that its row names",
                )
            )
        return log

    def drop_segments_of(self, log_ids: list[str], note: str) -> None:
        """Segments (and their source labels) a killed format-1 ingest commit appended
        before its log rows."""
        import pyarrow.compute as pc  # here: an ingest never needs it

        segments = self.segments.read(columns=["segment_id", "log_id"])
        doomed = segments.filter(pc.is_in(segments.column("log_id"), value_set=pa.array(log_ids)))
        if doomed.num_rows == 0:
            return
        ids = doomed.column("segment_id").to_pylist()
        self.segments.delete("log_id", log_ids, note)
        if self.labels.exists():
            self.labels.delete("segment_id", ids, f"{note}: source labels")

    def put_object(self, path: Path) -> str:
        """Place one file into objects/ with no row naming it; returns its sha256. A kill
        before the row lands leaves an orphan: use `transaction` to place and append."""
        sha, _size = hash_file(path)
        with self.lock():
            self.objects.place(path, sha)
        return sha

    def referenced_objects(self) -> set[str]:
        """Every object a row of the logs or runs table names."""
        table = self.logs.read(columns=["object_sha256", "source_files"])
        refs = set(table.column("object_sha256").to_pylist())
        if self.runs.exists():
            runs = self.runs.read(columns=["model_sha256", "predictions_sha256"])
            refs.update(runs.column("model_sha256").to_pylist())
            refs.update(runs.column("predictions_sha256").to_pylist())
        for files in table.column("source_files").to_pylist():
            refs.update(f["sha256"] for f in files or [])
        return refs

    def log_ids(self) -> set[str]:
        return set(self.logs.keys("log_id"))

    def logs_table(self) -> pa.Table:
        return self.logs.read()

    def commit_logs(self, staged: list[StagedLog], description: str) -> list[str]:
        """Place the objects and append the rows of `staged` atomically; returns new log ids.

        Logs already in the store (same id) are skipped, so ingesting the same bytes twice
        changes nothing. One transaction: segments first (until the log rows land they point
        at no log, and readers join on logs), their source labels, then the log rows, the
        commit point.
        """
        with self.lock():
            present = self.logs.present("log_id", [s.row["log_id"] for s in staged])
            fresh = list({s.row["log_id"]: s for s in staged}.values())  # a log found twice
            fresh = [s for s in fresh if s.row["log_id"] not in present]
            if not fresh:
                return []
            tx = self.transaction(description)
            for item in fresh:
                for path, sha in item.objects:
                    tx.place_object(path, sha)
            self._plan_segments(tx, pa.concat_tables([s.segments for s in fresh]))
            tx.append(self.logs, [s.row for s in fresh], key="log_id")
            tx.commit()
            return [s.row["log_id"] for s in fresh]

    def segment_ids(self) -> set[str]:
        return set(self.segments.keys("segment_id"))

    def segments_table(self) -> pa.Table:
        """Segments of the logs in the store (rows of a log whose commit died are left out)."""
        import pyarrow.compute as pc

        table = self.segments.read()
        logs = pa.array(sorted(self.log_ids()), pa.string())
        return table.filter(pc.is_in(table.column("log_id"), value_set=logs))

    def add_segments(self, rows: list[dict[str, Any]], description: str) -> int:
        """Append segments of logs already in the store (and the source labels they carry)
        in one transaction; ids already present are skipped."""
        with self.lock():
            tx = self.transaction(description)
            added = self._plan_segments(tx, segments_table(rows))
            tx.commit()
            return added

    def _plan_segments(self, tx: Transaction, segments: pa.Table) -> int:
        """Plan the rows of `segments` not yet in the store (the first of an id given twice),
        then their source labels (ids derived from the segment and label, so a retried
        commit adds none twice)."""
        if segments.num_rows == 0:
            return 0
        ids = segments.column("segment_id").to_pylist()
        seen = set(self.segments.present("segment_id", ids))
        keep = []
        for segment_id in ids:
            keep.append(segment_id not in seen)
            seen.add(segment_id)
        unique = _rows_where(segments, keep)
        tx.append(self.segments, unique, key="segment_id")
        labelled = _rows_where(unique, [bool(v) for v in unique.column("label").to_pylist()])
        events = source_label_events(labelled, datetime.now(UTC))
        if events.num_rows:
            event_ids = events.column("event_id").to_pylist()
            have = self.labels.present("event_id", event_ids)
            events = _rows_where(events, [e not in have for e in event_ids])
        tx.append(self.labels, events, key="event_id")
        return int(unique.num_rows)


def _rows_where(table: pa.Table, keep: list[bool]) -> pa.Table:
    """The rows of `table` where `keep` is true, as slices of its runs of kept rows (an
    ingest's process never imports pyarrow.compute, which `Table.filter` would)."""
    if all(keep):
        return table
    parts, start = [], None
    for row, kept in enumerate([*keep, False]):
        if kept and start is None:
            start = row
        elif not kept and start is not None:
            parts.append(table.slice(start, row - start))
            start = None
    return pa.concat_tables(parts) if parts else table.slice(0, 0)


def segments_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Rows of the segments table (dicts, as the segmenters make them) as an Arrow table."""
    return pa.Table.from_pylist(rows, schema=SEGMENTS_SCHEMA)


def source_label_events(segments: pa.Table, now: datetime) -> pa.Table:
    """The source label events of the labelled rows `segments`, made at `now`: each one's
    confidence is its segment's purity, its id derived from segment and label."""
    ids, labels = segments.column("segment_id").to_pylist(), segments.column("label").to_pylist()
    count = len(ids)
    columns = {
        "event_id": [source_event_id(i, lab) for i, lab in zip(ids, labels, strict=True)],
        "segment_id": ids,
        "label": labels,
        "author": ["source"] * count,
        "time": [now] * count,
        "origin": ["source"] * count,
        "confidence": segments.column("purity").to_pylist(),
        "note": [None] * count,
        "attributes": [None] * count,
    }
    arrays = [pa.array(columns[f.name], f.type) for f in LABELS_SCHEMA]  # typed: no inference
    return pa.Table.from_arrays(arrays, schema=LABELS_SCHEMA)


def source_event_id(segment_id: str, label: str) -> str:
    return hashlib.sha256(f"terrainlog-source-label|{segment_id}|{label}".encode()).hexdigest()[:16]


def read_marker(root: str | StorePath) -> dict[str, Any]:
    """The store's format marker, checked: a missing, garbled or foreign one is an error."""
    root = store_location(root)
    marker = root / MARKER
    if not marker.is_file():
        raise StoreError(
            f"{root}: not a terrainlog store (no {MARKER}); ingest something to create one"
        )
    try:
        meta = json.loads(marker.read_text())
        fmt = meta.get("format") if isinstance(meta, dict) else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StoreDamageError.of(
            Fault("store-meta-corrupt", marker, f"the store's marker does not read ({exc})")
        ) from exc
    if fmt is None:
        raise StoreDamageError.of(
            Fault("store-meta-corrupt", marker, "the store's marker names no format")
        )
    if fmt != STORE_FORMAT:
        raise StoreError(f"{root}: store format {fmt}, this terrainlog reads {STORE_FORMAT}")
    return dict(meta)


def _create(root: StorePath) -> None:
    """Make the store at `root` under its lock: of several processes creating it at once, one
    makes it and the others find it made."""
    if isinstance(root, Path) and root.exists() and not root.is_dir():
        raise StoreError(f"{root}: exists and is not a folder")
    if root.exists() and not (root / ".lock").exists() and not _fresh(root):
        # A folder no store creation touched: refuse before making a lock file in it.
        raise StoreError(f"{root}: folder exists, is not empty and is not a store")
    root.mkdir(parents=True, exist_ok=True)
    handle = _take_lock(root)
    try:
        if (root / MARKER).is_file():
            return
        if not _fresh(root):
            raise StoreError(f"{root}: folder exists, is not empty and is not a store")
        for sub in ("objects/sha256", "tables", "tmp", "journal"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        write_synced(root / MARKER, {"format": STORE_FORMAT})  # last: the store now exists
    finally:
        _drop_lock(handle)


def _fresh(root: StorePath) -> bool:
    """Empty but for the lock and what an interrupted creation made (empty skeleton folders)."""
    for entry in root.iterdir():
        if entry.name == ".lock":
            continue
        if entry.name not in SKELETON or not entry.is_dir():
            return False
        if any(p.is_file() for p in entry.rglob("*")):
            return False
    return True


def _take_lock(root: StorePath) -> Any:
    """Take the store's lock: an flock on `.lock`, or on S3 the lease object `.lock`."""
    if isinstance(root, BucketPath):
        lease = Lease(root / ".lock", "the store's writer lock")
        lease.acquire()
        return lease
    handle = (root / ".lock").open("a")
    fcntl.flock(handle, fcntl.LOCK_EX)
    return handle


def _drop_lock(handle: Any) -> None:
    if isinstance(handle, Lease):
        handle.release()
        return
    fcntl.flock(handle, fcntl.LOCK_UN)
    handle.close()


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


def _log_name(row: dict[str, Any]) -> str:
    return str(row.get("name") or row.get("log_name") or "?")
