"""Table maintenance: small files compacted, checkpoints, unreferenced files removed.

Every label event is one Delta commit of one small data file, so a day of labelling leaves
thousands of files that every reader would open. `optimize_table` rewrites the small live
files of a table into a few (`DeltaTable.optimize.compact`: one commit that removes them and
adds the compacted ones, the rows unchanged), writes a checkpoint (`create_checkpoint`, so
readers start from the compacted state instead of replaying commits), and removes the data
files no version within the retention still names (`vacuum`), except those of every version
a dataset or a retrain record pins (`keep_versions`), so a pinned dataset version loads the
same arrays however long ago it was made.

It runs:

- by itself after a label commit (`maintain_if_due`, called by `labels.events`) once the
  table has `Settings.compact_at` small live files; only where the store lock is free at
  that moment (a writer holding it, such as an ingest, is never waited for: the next commit
  tries again), and never raising (a failure is a warning: the label is committed). A
  long-lived writer (the label server) hands it to a `Maintainer` instead, whose own thread
  runs it, so that no labeller's key waits for a compaction (on S3 it can take seconds);
- by itself after an ingest's commits, the same way, for the tables it appended to;
- on demand: `terrainlog store optimize [--json]`, every table of the store.

A run that compacted a table makes its key index again (`store/keyindex.py`), so that the
next writer's first lookup loads it instead of reading every key of the table.

Each run is one store transaction's worth of bookkeeping: under the store lock, with a
journal entry (`journal/<txn>.json`, no rows to append and no objects to place: recovery of a
killed run only removes it; a compaction is one Delta commit, landed whole or not at all).
Label writers do not take the store lock, and deltalake's optimistic commits keep them
apart: a compaction only removes files, so an append beside it lands as usual, and a commit
that lost the race is retried by its writer (a compaction that lost it is tried again).

Time travel: a version of a table stays readable (`Table.read(version=N)`, `DeltaTable(...,
version=N)`) for `Settings.retention_hours` (default 0.25 h) after the next version replaced
it, and forever where a dataset version, a retrain record or a model event pins it. Past
that, vacuum removes the data files only it named and `store/expiry.py` removes its log files
(a pinned version keeps a checkpoint of its own and its files), so the files a table keeps on
disk follow what was committed within the retention, not the table's age. The retention is
never less than `MIN_RETENTION_HOURS`: a reader that loaded a version just before a
compaction may still be reading its files. A version meant to be read later is pinned by
recording a dataset of it (`terrainlog dataset create`).

Settings come from the environment: `TERRAINLOG_COMPACT_AT` (small files that make a
compaction due, default 64; 0 turns the automatic runs off), `TERRAINLOG_SMALL_FILE_MB`
(a data file under this counts as small, default 4; compaction merges small files into
files of about this size and leaves larger ones alone, so a run rewrites at most a few
megabytes however large the table), `TERRAINLOG_RETENTION_HOURS` (0.25,
fractions of an hour allowed).
"""

from __future__ import annotations

import fcntl
import os
import random
import re
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from terrainlog.errors import StoreError
from terrainlog.store.damage import _read_commit, raise_first, scan_table
from terrainlog.store.expiry import LogFile, expire_log, list_log, read_expired, window
from terrainlog.store.files import BucketPath, Lease, StorePath, delta_location, relative

if TYPE_CHECKING:
    from terrainlog.store.store import Store
    from terrainlog.store.tables import Table

__all__ = [
    "MIN_RETENTION_HOURS",
    "Maintainer",
    "Optimized",
    "Settings",
    "maintain_if_due",
    "optimize_store",
    "optimize_table",
    "pinned_versions",
]

MIN_RETENTION_HOURS = 0.05  # 3 minutes
COMPACT_ATTEMPTS = 6  # compactions lost to concurrent commits before a run gives up
_NO_SCHEMA = pa.schema([])  # of tables other modules own: maintenance only moves their head
_VERSION_COLUMN = re.compile(r"([a-z][a-z0-9_]*)_version\Z")


@dataclass(frozen=True)
class Settings:
    """When maintenance runs by itself and what it keeps (see the module)."""

    compact_at: int = 64  # small live data files that make a compaction due (0: never)
    small_file_bytes: int = 4 * 1024 * 1024  # a data file under this counts as small
    retention_hours: float = 0.25  # how long replaced versions no dataset pins stay readable

    @classmethod
    def from_env(cls) -> Settings:
        """The settings of `TERRAINLOG_COMPACT_AT`, `TERRAINLOG_SMALL_FILE_MB` and
        `TERRAINLOG_RETENTION_HOURS` (defaults where unset); a value that is not a number
        is an error naming the variable."""
        return cls(
            compact_at=int(_number("TERRAINLOG_COMPACT_AT", cls.compact_at)),
            small_file_bytes=int(
                _number("TERRAINLOG_SMALL_FILE_MB", cls.small_file_bytes / 2**20) * 2**20
            ),
            retention_hours=max(
                MIN_RETENTION_HOURS, _number("TERRAINLOG_RETENTION_HOURS", cls.retention_hours)
            ),
        )


def _number(name: str, default: float) -> float:
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise StoreError(f"${name}: {text!r} is not a number") from None
    if value < 0:
        raise StoreError(f"${name}: {text!r} is negative")
    return value


@dataclass
class Optimized:
    """What one table's maintenance did."""

    table: str
    version_before: int | None
    version_after: int | None
    files_before: int  # live data files
    files_after: int
    files_compacted: int  # small files rewritten
    files_added: int  # the files they became
    checkpoint: int | None  # the version a checkpoint was written at
    files_removed: int  # unreferenced files vacuum deleted
    log_files_removed: int = 0  # commit and checkpoint files past the retention (expiry.py)
    pinned: list[int] = field(default_factory=list)  # versions whose files were kept
    seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def small_files(table: Table, settings: Settings) -> int:
    """How many live data files of `table` are small, from its last damage scan (no I/O)."""
    scan = table._scan  # the scan its last commit made or brought up to date
    if scan is None:
        return 0
    limit = settings.small_file_bytes
    return sum(1 for size in scan.live.values() if size is not None and size < limit)


def compaction_due(table: Table, settings: Settings) -> bool:
    """Whether `table` has `compact_at` small live files or more, from its last scan (no I/O)."""
    return settings.compact_at > 0 and small_files(table, settings) >= settings.compact_at


def maintain_if_due(store: Store, table: Table, settings: Settings | None = None) -> None:
    """After a commit to `table`: compact it (and the rest of `optimize_table`) when it has
    `compact_at` small live files or more and the store lock is free now. Never raises: a
    failure is a warning (the commit before it stands)."""
    try:
        settings = settings or Settings.from_env()
        if not compaction_due(table, settings):
            return
        with _lock_if_free(store) as taken:
            if taken:
                optimize_table(store, table, settings=settings, locked=True)
    except Exception as exc:  # the label is committed; maintenance is tried again later
        warnings.warn(f"{table.path}: maintenance skipped: {exc}", stacklevel=2)


class Maintainer:
    """`maintain_if_due` in a thread of its own, for a writer that must not wait for it.

    Called as `maintain_if_due` is, after a commit (`maintainer(store, table)`): it only
    looks at the table's last scan (no I/O) and, where a compaction is due, wakes its thread,
    which runs `maintain_if_due` on that table while the writer goes on. The writer's next
    commits land beside it (a compaction only removes files; deltalake keeps the commits
    apart). One table at a time; a request for a table already waiting is one request.
    `stop` ends the thread after the run in progress, if any (a kill mid-run is recovered as
    any run is: it is journalled)."""

    def __init__(self, settings: Settings | None = None) -> None:
        self.settings = settings
        self.runs = 0  # maintenance runs started by this maintainer's thread
        self._due: dict[str, tuple[Store, Table]] = {}
        self._cond = threading.Condition()
        self._stopped = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name="table-maintenance", daemon=True)
        self._thread.start()

    def __call__(self, store: Store, table: Table) -> None:
        if not compaction_due(table, self.settings or Settings.from_env()):
            return
        with self._cond:
            self._due[str(table.path)] = (store, table)
            self._cond.notify()

    def idle(self) -> bool:
        """True when nothing waits and no run is in progress."""
        with self._cond:
            return not self._due and not self._busy

    def stop(self, timeout_s: float = 1.0) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._due and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                _, (store, table) = self._due.popitem()
                self._busy = True
                self.runs += 1
            try:
                maintain_if_due(store, table, self.settings)  # never raises
            finally:
                with self._cond:
                    self._busy = False


def optimize_store(
    store: Store, *, settings: Settings | None = None, retention_hours: float | None = None
) -> list[Optimized]:
    """Maintain every table of the store (`terrainlog store optimize`), under the store lock."""
    from terrainlog.store.tables import Table

    settings = settings or Settings.from_env()
    own = {t.path: t for t in (store.logs, store.segments, store.labels, store.runs)}
    done = []
    with store.lock():
        pinned = pinned_versions(store)
        for path in store.table_paths():
            table = own.get(path) or Table(path, _NO_SCHEMA)
            if not table.exists():
                continue
            done.append(
                optimize_table(
                    store,
                    table,
                    settings=settings,
                    retention_hours=retention_hours,
                    pinned=pinned,
                    locked=True,
                )
            )
    return done


def _index_again(table: Table) -> None:
    """The key index of `table` made from its compacted files and kept in the store's cache
    (keyindex.py), so that the next writer's first lookup loads it instead of reading every
    key again (a compaction removed the files the old index named). Not on S3 (no cache)."""
    from terrainlog.store.keyindex import index_path, save_index

    if not table.schema.names or table.schema.field(0).type != pa.string():
        return  # a table opened without its schema (`optimize_store` of a foreign table)
    column = table.schema.names[0]
    if index_path(table.path, column) is not None:
        save_index(table.path, column, table.key_index(column))


def optimize_table(
    store: Store,
    table: Table,
    *,
    settings: Settings | None = None,
    retention_hours: float | None = None,
    pinned: dict[str, set[int]] | None = None,
    locked: bool = False,
) -> Optimized:
    """Compact the small live files of `table`, write a checkpoint and vacuum what no
    version within the retention (nor any pinned version) names; under the store lock and a
    journal entry. `retention_hours` (default: the settings') below `MIN_RETENTION_HOURS`
    may pull files from under readers in flight: only for tests and a quiet store."""
    from deltalake import DeltaTable

    settings = settings or Settings.from_env()
    hours = settings.retention_hours if retention_hours is None else retention_hours
    started = time.perf_counter()
    with _maybe_locked(store, locked), _journalled(store, table):
        raise_first(scan_table(table.path).faults)  # never rewrite a damaged table
        pins = sorted(
            (pinned if pinned is not None else pinned_versions(store)).get(table.path.name, set())
        )
        uri, options = delta_location(table.path)
        delta = DeltaTable(uri, storage_options=options)
        before = int(delta.version())
        files_before = len(delta.file_uris())
        small = _small_count(delta, settings.small_file_bytes)
        compacted = added = 0
        if small > 1:
            metrics = _compact(delta, table, settings)
            compacted = int(metrics.get("numFilesRemoved", 0))
            added = int(metrics.get("numFilesAdded", 0))
        delta.update_incremental()
        checkpoint = None
        if int(delta.version()) != before or small > 1:
            delta.create_checkpoint()
            checkpoint = int(delta.version())
        newest = int(delta.version())
        kept = [v for v in pins if v <= newest]
        log = list_log(table.path)
        start, horizon = window(log, hours)
        pinned_before = _checkpoint_pins(table, log, kept, horizon)
        # The versions whose files the window's readers may use: the pinned ones, and the
        # one before each commit since the window began that removed files (a file of any
        # version in the window is live in one of those, or now).
        readable = [v for v in kept if horizon is None or v >= horizon or v in pinned_before]
        keep = sorted({*readable, *_window_keeps(log, start, newest)})
        # A vacuum commits (twice) even with nothing to remove, and names the files the
        # log removed whether or not an earlier vacuum deleted them: look first. Retention
        # 0 with the versions to keep named: deltalake's whole hours are too coarse.
        doomed = delta.vacuum(
            retention_hours=0, dry_run=True, enforce_retention_duration=False, keep_versions=keep
        )
        removed = [name for name in doomed if (table.path / name).is_file()]
        if removed:
            delta.vacuum(
                retention_hours=0,
                dry_run=False,
                enforce_retention_duration=False,
                keep_versions=keep,
                post_commithook_properties=_no_log_cleanup(),
                commit_properties=_properties(f"vacuum {table.path.name}"),
            )
        delta.update_incremental()
        after = int(delta.version())
        files_after = len(delta.file_uris())
        table.note_head()
        if compacted:
            _index_again(table)
        log_removed = 0
        if horizon is not None:
            log_removed = expire_log(table.path, log, horizon, pinned_before)
    return Optimized(
        table=relative(table.path, store.root),
        version_before=before,
        version_after=after,
        files_before=files_before,
        files_after=files_after,
        files_compacted=compacted,
        files_added=added,
        checkpoint=checkpoint,
        files_removed=len(removed),
        log_files_removed=log_removed,
        pinned=kept,
        seconds=round(time.perf_counter() - started, 3),
    )


def _compact(delta: Any, table: Table, settings: Settings) -> dict[str, Any]:
    """`optimize.compact`, tried again on the newest version where label writers committed
    in between and its commit lost the race (the rewritten files are then left for vacuum)."""
    from deltalake.exceptions import CommitFailedError

    for attempt in range(COMPACT_ATTEMPTS):
        try:
            metrics: dict[str, Any] = delta.optimize.compact(
                target_size=settings.small_file_bytes,  # larger files are left as they are
                commit_properties=_properties(f"optimize {table.path.name}"),
                post_commithook_properties=_no_log_cleanup(),
            )
            return metrics
        except CommitFailedError as exc:
            if attempt == COMPACT_ATTEMPTS - 1:
                raise StoreError(
                    f"{table.path}: compaction lost {COMPACT_ATTEMPTS} commits in a row to "
                    f"other writers ({exc}); nothing changed, run it again"
                ) from exc
            time.sleep(0.05 * 2**attempt * (0.5 + random.random()))
            delta.update_incremental()
    raise AssertionError("unreachable")


def pinned_versions(store: Store) -> dict[str, set[int]]:
    """Table name -> the versions of it that a row of another table pins: every
    `<table>_version` column of the store's tables (datasets, retrain records and model
    events record the logs, segments and labels versions they read)."""
    from deltalake import DeltaTable

    names = {p.name for p in store.table_paths()}
    pins: dict[str, set[int]] = {}
    for path in store.table_paths():
        uri, options = delta_location(path)
        try:
            delta = DeltaTable(uri, storage_options=options)
        except Exception:  # no commit yet, or damaged: optimize_table names the damage
            continue
        columns = [
            n
            for n in delta.schema().to_arrow().names
            if (m := _VERSION_COLUMN.match(n)) and m[1] in names
        ]
        if not columns:
            continue
        rows = delta.to_pyarrow_table(columns=columns, engine="datafusion")
        for column in columns:
            target = pins.setdefault(column.removesuffix("_version"), set())
            target.update(int(v) for v in rows.column(column).to_pylist() if v is not None)
    return pins


def _small_count(delta: Any, limit: int) -> int:
    actions = delta.get_add_actions(flatten=True)
    sizes = actions.column("size_bytes").to_pylist() if actions.num_rows else []
    return sum(1 for size in sizes if size is not None and size < limit)


def _window_keeps(log: list[LogFile], start: int | None, newest: int) -> set[int]:
    """The version before each commit after `start` that removed data files (a compaction,
    a delete, a roll-back): read from the window's commit files only."""
    if start is None:
        return {newest}
    keeps = {newest}
    for entry in log:
        if entry.kind == "json" and entry.version > start and _read_commit(entry.path).removes:
            keeps.add(entry.version - 1)
    return keeps


def _checkpoint_pins(
    table: Table, log: list[LogFile], pins: list[int], horizon: int | None
) -> list[int]:
    """Give each pinned version before `horizon` (where the log is about to be cut) a
    checkpoint of its own, so that it reads once the commits around it are gone; returns
    those that are readable (a pin whose log expired before it was pinned is lost already:
    left out, never a reason to stop)."""
    from deltalake import DeltaTable

    if horizon is None:
        return []
    have = {f.version for f in log if f.kind == "checkpoint.parquet"}
    previous = read_expired(table.path)
    readable = []
    for version in pins:
        if version >= horizon:
            continue
        if version not in have:
            if previous is not None and not previous.readable(version):
                continue
            DeltaTable(
                table.uri, version=version, storage_options=table.storage_options
            ).create_checkpoint()
        readable.append(version)
    return readable


def _properties(description: str) -> Any:
    from deltalake import CommitProperties

    return CommitProperties(custom_metadata={"terrainlog.operation": description})


def _no_log_cleanup() -> Any:
    from deltalake import PostCommitHookProperties

    return PostCommitHookProperties(create_checkpoint=True, cleanup_expired_logs=False)


@contextmanager
def _journalled(store: Store, table: Table) -> Iterator[None]:
    """A journal entry for the run (no appends, no objects: recovery of a killed run only
    removes it), removed once the run is over."""
    from terrainlog.store.journal import write_synced

    tx = store.transaction(f"optimize {relative(table.path, store.root)}")
    journal = store.root / "journal" / f"{tx.txn}.json"
    journal.parent.mkdir(exist_ok=True)
    write_synced(journal, tx._entry([]))
    try:
        yield
    finally:
        journal.unlink(missing_ok=True)


@contextmanager
def _maybe_locked(store: Store, locked: bool) -> Iterator[None]:
    if locked:
        yield
        return
    with store.lock():
        yield


@contextmanager
def _lock_if_free(store: Store) -> Iterator[bool]:
    """The store lock where nobody holds it now (this Store re-enters its own): whether it
    was taken."""
    with store._mutex:
        if store._held:  # this process holds it (e.g. a transaction is committing)
            with store.lock():
                yield True
            return
        handle = _try_take(store.root)
        if handle is None:
            yield False
            return
        store._handle, store._held = handle, 1
        try:
            yield True
        finally:
            store._held = 0
            store._handle = None
            _release(handle)


def _try_take(root: StorePath) -> Any:
    if isinstance(root, BucketPath):
        lease = Lease(root / ".lock", "the store's writer lock")
        return lease if lease.try_acquire() else None
    assert isinstance(root, Path)
    handle = (root / ".lock").open("a")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


def _release(handle: Any) -> None:
    if isinstance(handle, Lease):
        handle.release()
        return
    fcntl.flock(handle, fcntl.LOCK_UN)
    handle.close()
