"""The store's Delta Lake tables and their schemas.

Each `Table` keeps one deltalake handle at the newest version and brings it up to date by
reading only the commits it has not seen (`update_incremental`), instead of loading the whole
log for every append, read and version check; the handle is loaded afresh every
`HANDLE_REFRESH` commits (a deltalake handle that went through many commits makes each
further commit slower, one loaded from the newest checkpoint does not). The values of a key
column (`Table.keys`, what commits check new rows against) come from the table's live data
files, kept per process and extended by the files added since: a data file never changes
once written. `Table.present` (which of some ids a table holds: what a commit asks) looks
the ids up in a key index (keyindex.py: the column's ids as sorted integers, kept in the
store's cache with the data files they came from, so that a new process reads only the
files added since), never making a Python set of every key of a large table nor reading
the whole column in each process; its last answer per column is kept with the live files
it came from, so the same ids asked again while no file was added or removed (a commit's
planning, then the journal's check) are not looked up twice, and a concurrent writer's
commit is seen.

The damage checks before each append and read (`Table.check`) start from the table's last
clean scan in this process and look only at what came since (`damage.scan_since`): the
commit files after the version it knew, stat'ed one by one by name, never a listing of the
log, and the data files they add.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import pyarrow as pa
from deltalake import DeltaTable, write_deltalake
from deltalake.exceptions import DeltaError

from terrainlog.store.damage import (
    StoreDamageError,
    TableScan,
    _read_commit,
    commit_file,
    note_head,
    parquet_input,
    raise_first,
    read_head,
    scan_since,
    scan_table,
)
from terrainlog.store.expiry import check_readable
from terrainlog.store.files import StorePath, delta_location
from terrainlog.store.keyindex import KeyIndex, load_index, save_index

__all__ = ["LABELS_SCHEMA", "LOGS_SCHEMA", "RUNS_SCHEMA", "SEGMENTS_SCHEMA", "Added", "Table"]

APPEND_ATTEMPTS = 12  # commits lost to concurrent writers before an append gives up
HANDLE_REFRESH = 64  # commits through one deltalake handle before it is loaded afresh

LOGS_SCHEMA = pa.schema(
    [
        pa.field("log_id", pa.string(), nullable=False),
        pa.field("name", pa.string(), nullable=False),
        pa.field("source_kind", pa.string(), nullable=False),
        pa.field("source_path", pa.string(), nullable=False),
        pa.field("source_sha256", pa.string(), nullable=False),
        pa.field(
            "source_files",
            pa.list_(
                pa.struct([("path", pa.string()), ("sha256", pa.string()), ("bytes", pa.int64())])
            ),
        ),
        pa.field("profile", pa.string(), nullable=False),
        pa.field("profile_sha256", pa.string(), nullable=False),
        pa.field("robot", pa.string(), nullable=False),
        pa.field("start_ns", pa.int64(), nullable=False),
        pa.field("duration_s", pa.float64(), nullable=False),
        pa.field("rate_hz", pa.float64(), nullable=False),
        pa.field("sample_count", pa.int64(), nullable=False),
        pa.field("channels", pa.list_(pa.string())),
        pa.field(
            "channel_stats",
            pa.list_(
                pa.struct(
                    [
                        ("channel", pa.string()),
                        ("fields", pa.int32()),
                        ("source_samples", pa.int64()),
                        ("valid_samples", pa.int64()),
                        ("gaps", pa.int32()),
                    ]
                )
            ),
        ),
        pa.field("terrain", pa.string(), nullable=True),
        pa.field("object_sha256", pa.string(), nullable=False),
        pa.field("object_bytes", pa.int64(), nullable=False),
        pa.field("terrainlog_version", pa.string(), nullable=False),
        pa.field("ingested_at", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("warnings", pa.list_(pa.string())),
        # Named groups of the profile's file patterns other than run (e.g. user, manoeuvre);
        # absent in stores made before it: read as null, added on the next append.
        pa.field("meta", pa.map_(pa.string(), pa.string()), nullable=True),
    ]
)

SEGMENTS_SCHEMA = pa.schema(
    [
        pa.field("segment_id", pa.string(), nullable=False),
        pa.field("log_id", pa.string(), nullable=False),
        pa.field("kind", pa.string(), nullable=False),
        pa.field("member", pa.string(), nullable=False),
        pa.field("start_index", pa.int64(), nullable=False),
        pa.field("end_index", pa.int64(), nullable=False),
        pa.field("start_ns", pa.int64(), nullable=False),
        pa.field("end_ns", pa.int64(), nullable=False),
        pa.field("start_m", pa.float64(), nullable=True),
        pa.field("end_m", pa.float64(), nullable=True),
        pa.field("sample_count", pa.int64(), nullable=False),
        pa.field("params", pa.string(), nullable=False),
        pa.field("label", pa.string(), nullable=True),
        pa.field("purity", pa.float64(), nullable=True),
    ]
)

# Append-only label events. The current label of a segment is its latest event (by time, then
# event_id); an event with a null label clears it. History is never rewritten.
LABELS_SCHEMA = pa.schema(
    [
        pa.field("event_id", pa.string(), nullable=False),
        pa.field("segment_id", pa.string(), nullable=False),
        pa.field("label", pa.string(), nullable=True),  # null: the label is cleared
        pa.field("author", pa.string(), nullable=False),
        pa.field("time", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("origin", pa.string(), nullable=False),  # source | human | model:<run id>
        pa.field("confidence", pa.float64(), nullable=True),
        pa.field("note", pa.string(), nullable=True),
        pa.field("attributes", pa.string(), nullable=True),  # JSON {name: value} (softness…)
    ]
)

# One row per training run: what it read, what it fitted, how it scored.
RUNS_SCHEMA = pa.schema(
    [
        pa.field("run_id", pa.string(), nullable=False),
        pa.field("created_at", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("dataset", pa.string(), nullable=False),  # NAME@N
        pa.field("dataset_sha256", pa.string(), nullable=False),  # the version's index hash
        pa.field("pipeline", pa.string(), nullable=False),
        pa.field("params", pa.string(), nullable=False),  # JSON
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("split", pa.string(), nullable=False),  # how folds were made, e.g. "run, 5 folds"
        pa.field("classes", pa.list_(pa.string())),
        pa.field("metrics", pa.string(), nullable=False),  # JSON: pooled out-of-fold metrics
        pa.field("fold_metrics", pa.string(), nullable=False),  # JSON: one entry per fold
        pa.field("fit_seconds", pa.float64(), nullable=False),  # all folds
        pa.field("model_sha256", pa.string(), nullable=False),  # object: the final model
        pa.field("predictions_sha256", pa.string(), nullable=False),  # object: OOF parquet
        pa.field("terrainlog_version", pa.string(), nullable=False),
    ]
)


@dataclass(frozen=True)
class Added:
    """What `Table.added` read: the rows of the data files added since a set of files."""

    version: int | None  # the version `files` are the live data files of (None: no table)
    files: frozenset[str]  # the live data files at `version`
    rows: pa.Table  # those of the files read (of every live file where `whole`)
    read: int  # data files read
    whole: bool  # `rows` is the whole table (no `since`, or rows hidden by deletion vectors)
    removed: frozenset[str]  # files of `since` no longer live (a compaction, a delete)
    live_rows: int | None  # rows of `files` as their commits count them (None: one did not)


class Table:
    """One Delta table of the store, appended to and read whole or at a version.

    Reads check the table's log against its data files first (`damage.scan_table`, cheap and
    cached) and turn what deltalake or pyarrow raise on a damaged table into `StoreDamageError`,
    naming the table; every commit moves the table's head mark, so a lost newest commit is
    noticed instead of read as an older table.
    """

    def __init__(self, path: StorePath, schema: pa.Schema) -> None:
        self.path = path
        self.schema = schema
        self.uri, self.storage_options = delta_location(path)
        self._handle: DeltaTable | None = None  # at the newest version this Table saw
        self._handle_origin: tuple[int, int | str] | None = None  # of its first commit
        self._handle_base = 0  # the version the handle was loaded at
        self._handle_lock = threading.RLock()  # one thread at a time uses the handle
        self._scan: TableScan | None = None  # the last clean cheap scan of the newest version
        self._scan_origin: tuple[int, int | str] | None = None
        # column -> (live files, ids asked, those present): `present`'s last answer per column
        self._asked: dict[str, tuple[frozenset[str], frozenset[str], frozenset[str]]] = {}
        # column -> `present`'s key index with the rows this Table committed (_note_written)
        self._written: dict[str, KeyIndex] = {}

    def delta(self, version: int | None = None) -> DeltaTable:
        """The deltalake table (at `version`, default the newest), opened with the store's
        storage options: a fresh handle the caller owns."""
        return DeltaTable(self.uri, version=version, storage_options=self.storage_options)

    @contextmanager
    def _newest(self) -> Iterator[DeltaTable]:
        """This Table's own handle, brought up to the newest version, held under a lock for
        the block. Reopened when the table was removed and made again (its first commit is
        another file, or the log holds fewer versions than the handle has seen) and after
        any error inside the block."""
        with self._handle_lock:
            handle = self._handle
            newest = self.scan().newest
            origin = self._scan_origin
            stale = handle is None or origin != self._handle_origin or newest is None
            with self._guard("read"):
                if (
                    stale
                    or handle is None
                    or handle.version() > (newest or 0)
                    or (newest or 0) - self._handle_base >= HANDLE_REFRESH
                ):
                    handle = self.delta()
                    self._handle_base = int(handle.version())
                elif handle.version() != newest:  # another writer committed since
                    try:
                        handle.update_incremental()
                    except DeltaError:  # the commits after it expired (store/expiry.py)
                        handle = self.delta()
                        self._handle_base = int(handle.version())
            self._handle, self._handle_origin = handle, origin
            try:
                yield handle
            except BaseException:
                self._handle = None
                raise

    def scan(self) -> TableScan:
        """The cheap damage scan of the newest version (`damage.scan_table`), brought up from
        this Table's last clean one by what was committed since (`damage.scan_since`); a
        table made again at the same place is scanned whole."""
        with self._handle_lock:
            origin = self._origin()
            previous, self._scan = self._scan, None  # scan_since takes the old one over
            if previous is None or origin != self._scan_origin:
                scan = scan_table(self.path)
            else:
                scan = scan_since(self.path, previous)
            self._scan_origin = origin
            if not scan.faults and scan.newest is not None:
                self._scan = scan
            return scan

    def _origin(self) -> tuple[int, int | str] | None:
        """What tells this table's first commit file from one of a table made again at the
        same place: its size and modification time (or ETag); None once log clean-up has
        removed it."""
        try:
            stat = (self.path / "_delta_log" / f"{0:020d}.json").stat()
        except OSError:
            return None
        return (stat.st_size, getattr(stat, "etag", stat.st_mtime_ns))

    def keys(self, column: str) -> frozenset[str]:
        """Every value of the key column `column` at the newest version (empty without a
        commit), after the same damage checks as `read`."""
        if not self.exists():
            return frozenset()
        scan = self.scan()
        raise_first(scan.faults)
        if scan.deletion_vectors:  # rows hidden by a vector: only deltalake knows which
            table = self.read(columns=[column])
            return frozenset(str(v) for v in table.column(column).to_pylist() if v is not None)
        return _live_keys(self.path, scan, column)

    def present(self, column: str, values: Iterable[str]) -> set[str]:
        """Those of `values` that the key column `column` holds at the newest version:
        `set(values) & keys(column)`, after the same checks, without making the whole key
        set in Python (what a commit into a large store asks). The column's ids are in a
        key index (`_live_index`), kept in the store's cache and per process and extended
        by the files added since; ids all among those of the last lookup, over the same
        live files, get its answer."""
        wanted = set(values)
        if not wanted or not self.exists():
            return set()
        scan = self.scan()
        raise_first(scan.faults)
        live = frozenset(scan.live)
        asked = self._asked.get(column)
        fresh = asked is not None and asked[0] == live and not scan.deletion_vectors
        if asked is not None and fresh and wanted <= asked[1]:  # the same files, the same ids
            return wanted & asked[2]
        known = _TABLE_KEYS.get((str(self.path), column))
        if scan.deletion_vectors or (known is not None and known[0] == live):
            return wanted & self.keys(column)  # a vector: deltalake's read; else made already
        index, mine = _live_index(self.path, scan, column, self._written.get(column))
        if mine:
            self._written[column] = index
        else:  # a file it named is gone (a compaction, a delete): the process's index now
            self._written.pop(column, None)
        found = index.present(wanted)
        self._asked[column] = (live, frozenset(wanted), frozenset(found))
        return found

    def key_index(self, column: str) -> KeyIndex:
        """The ids of the key column `column` at the newest version as the `KeyIndex` that
        `present` looks ids up in (its `present` answers as `Table.present` did then),
        after the same checks: a snapshot the caller may keep (an ingest's stored logs)."""
        if not self.exists():
            return KeyIndex()
        scan = self.scan()
        raise_first(scan.faults)
        if scan.deletion_vectors:  # rows hidden by a vector: only deltalake knows which
            return KeyIndex().grown([], [pa.array(sorted(self.keys(column)), pa.string())])
        index, mine = _live_index(self.path, scan, column, self._written.get(column))
        if mine:
            self._written[column] = index
        else:  # a file it named is gone (a compaction, a delete): the process's index now
            self._written.pop(column, None)
        return index

    def key_map(self, key: str, value: str) -> dict[str, str]:
        """Each value of the key column `key` with the value of column `value` in its row,
        at the newest version, kept per process like `keys` (the caller must not change
        it)."""
        if not self.exists():
            return {}
        scan = self.scan()
        raise_first(scan.faults)
        if scan.deletion_vectors:
            table = self.read(columns=[key, value])
            return _pairs(table, key, value)
        return _live_map(self.path, scan, key, value)

    def lookup(self, key: str, values: Iterable[str], columns: list[str]) -> pa.Table:
        """The rows (columns `key` and `columns`) whose `key` is one of `values`, at the
        newest version: each live data file's columns filtered in Arrow, nothing kept and
        no Python object made per row of the table (what a check of a few new rows against
        a large table needs)."""
        import pyarrow.compute as pc  # here: an ingest never needs it (its import: 25 ms)

        names = [key, *columns]
        schema = pa.schema([self.schema.field(n) for n in names])
        wanted = pa.array(sorted(set(values)), pa.string())
        if not len(wanted) or not self.exists():
            return schema.empty_table()
        scan = self.scan()
        raise_first(scan.faults)
        if scan.deletion_vectors:
            table = self.read(columns=names)
            return table.filter(pc.is_in(table.column(key), value_set=wanted))
        if len(columns) == 1 and (str(self.path), key, columns[0]) in _TABLE_MAPS:
            # This process keeps a map of them already: brought up by the files since.
            pairs = self.key_map(key, columns[0])
            hits = [(k, pairs[k]) for k in wanted.to_pylist() if k in pairs]
            rows = {key: [k for k, _ in hits], columns[0]: [v for _, v in hits]}
            return pa.table(rows).cast(schema)
        parts = []
        for name in sorted(scan.live):
            data = _read_file(self.path / name, names)
            data = _with_new_columns(data, schema).select(names).cast(schema)
            parts.append(data.filter(pc.is_in(data.column(key), value_set=wanted)))
        return pa.concat_tables(parts) if parts else schema.empty_table()

    def row_count(self) -> int:
        """Rows at the newest version, from the row counts the commits' statistics give the
        live data files (none of them read); read where a file has no count or a deletion
        vector hides rows."""
        if not self.exists():
            return 0
        scan = self.scan()
        raise_first(scan.faults)
        counts = [scan.records.get(name) for name in scan.live]
        if scan.deletion_vectors or any(c is None for c in counts):
            return int(self.read(columns=[self.schema.names[0]]).num_rows)
        return sum(c for c in counts if c is not None)

    def added(self, since: frozenset[str] | None = None) -> Added:
        """The rows of the live data files that are not in `since` (the `files` of an earlier
        `Added`): what commits since then added, read file by file, never the whole table
        (a data file never changes once written). Without `since`, or where a deletion
        vector hides rows, the whole table. Files a compaction rewrote come back as added
        (their rows are rows known already) and the files they replaced as `removed`."""
        if not self.exists():
            return Added(None, frozenset(), self.schema.empty_table(), 0, True, frozenset(), 0)
        with self._handle_lock:  # the scan's file maps are extended in place by the next one
            scan = self.scan()
            raise_first(scan.faults)
            files = frozenset(scan.live)
            counts = [scan.records.get(name) for name in files]
            version, vectors = scan.newest, scan.deletion_vectors
        live_rows = None if None in counts else sum(c for c in counts if c is not None)
        if vectors:
            return Added(version, files, self.read(version), len(files), True, frozenset(), None)
        new = files if since is None else files - since
        rows = [_file_rows(self.path / name, self.schema) for name in sorted(new)]
        table = pa.concat_tables(rows) if rows else self.schema.empty_table()
        removed = frozenset() if since is None else since - files
        return Added(version, files, table, len(new), since is None, removed, live_rows)

    def exists(self) -> bool:
        """Whether the table has a commit (a table whose log is damaged exists too)."""
        log = self.path / "_delta_log"
        if read_head(self.path) is not None:
            return True
        return log.is_dir() and any(
            p.name.endswith((".json", ".checkpoint.parquet")) for p in log.iterdir()
        )

    def note_head(self) -> None:
        """Move the table's head mark to the newest version in its log: writers that commit
        with deltalake directly (not through `append`) call it after each commit, so that a
        later loss of that commit is noticed."""
        newest = self.scan().newest
        if newest is not None:
            note_head(self.path, newest)

    def check(self, version: int | None = None) -> None:
        """Raise `StoreDamageError` for the first fault a read of `version` would meet
        (`StoreError` where that version has expired: store/expiry.py)."""
        if version is None:
            raise_first(self.scan().faults)
        else:
            check_readable(self.path, version)  # expired: one clear error, not a fault
            raise_first(scan_table(self.path, upto=version).faults)

    def append(
        self, rows: list[dict[str, Any]] | pa.Table, description: str, *, txn: str = ""
    ) -> int:
        """Append rows (dicts, or an Arrow table with the schema's columns) in one commit,
        retrying when another writer took the version first; returns the new table version."""
        from deltalake.exceptions import CommitFailedError

        if isinstance(rows, pa.Table):
            data = rows if rows.schema.equals(self.schema) else _conformed(rows, self.schema)
        else:
            data = pa.Table.from_pylist(rows, schema=self.schema)
        if not self.exists():
            return self._create(data, description, txn)
        self.check()  # never write onto a damaged log (a lost head would be re-made)
        for attempt in range(APPEND_ATTEMPTS):
            try:
                return self.commit(data, description, txn=txn)
            except CommitFailedError:
                if attempt == APPEND_ATTEMPTS - 1:
                    raise
                time.sleep(min(1.0, 0.02 * 2**attempt) * (0.5 + random.random()))
        raise AssertionError("unreachable")

    def commit(
        self, data: pa.Table, description: str, *, txn: str = "", retries: int | None = None
    ) -> int:
        """One commit of `data` onto the newest version of an existing table, after the
        damage checks of what changed since this Table last looked; moves the head mark and
        returns the new version. A commit lost to another writer (deltalake's own `retries`
        spent) raises `CommitFailedError`: nothing landed, the caller may try again."""
        with self._newest() as handle:
            if self._scan is None:  # the scan _newest made found faults: never write then
                raise_first(self.scan().faults)
            with self._guard("append to"):
                stored = set(handle.schema().to_arrow().names)
            write_deltalake(
                handle,
                data,
                mode="append",
                schema_mode=None if set(self.schema.names) <= stored else "merge",
                commit_properties=_commit_properties(description, txn, retries),
                post_commithook_properties=_post_commit(),
            )
            version = int(handle.version())  # the handle moved to its own commit
        note_head(self.path, version)
        self._note_written(version, data)
        return version

    def _create(self, data: pa.Table, description: str, txn: str) -> int:
        """The table's first commit (or an append, where another writer made it first)."""
        write_deltalake(
            self.uri,
            data,
            storage_options=self.storage_options,
            mode="append",
            commit_properties=_commit_properties(description, txn),
            post_commithook_properties=_post_commit(),
        )
        with self._guard("read"), self._newest() as handle:
            version = int(handle.version())
        note_head(self.path, version)
        if version == 0:  # only then surely this write's commit
            self._note_written(version, data)
        return version

    def _note_written(self, version: int, data: pa.Table) -> None:
        """After this Table's own commit of `data` at `version`: its key indexes (the first
        column's, for a table just made) take the rows written, since the data files that
        commit added hold exactly those rows, so that its next `present` does not read them
        back. Only where that commit is the only change to the live files since the index;
        otherwise the files are read as ever. Kept by this Table alone: another one (as
        another process) reads those files."""
        commit = _read_commit(commit_file(self.path, version))
        if commit.problem is not None or commit.removes or commit.vectors or not commit.adds:
            return
        scan = self.scan()
        if scan.faults or scan.deletion_vectors or scan.newest != version:
            return
        live, adds = frozenset(scan.live), frozenset(p for p, _s, _r in commit.adds)
        path = str(self.path)
        known = {c for (p, c) in list(_TABLE_INDEX) if p == path} | set(self._written)
        for column in known or {self.schema.names[0]}:
            index = self._written.get(column) or _TABLE_INDEX.get((path, column), KeyIndex())
            if column in data.column_names and index.files | adds == live > index.files:
                self._written[column] = index.grown(sorted(adds), [data.column(column)])

    def read(self, version: int | None = None, columns: list[str] | None = None) -> pa.Table:
        """The table (or some `columns` of it) at `version` (default: the newest)."""
        names = self.schema.names if columns is None else columns
        schema = pa.schema([self.schema.field(n) for n in names])
        if not self.exists():
            return schema.empty_table()
        self.check(version)
        with self._guard("read"):
            if version is None:
                with self._newest() as table:
                    data = _read_columns(table, names)
            else:
                data = _read_columns(self.delta(version), names)
        data = _with_new_columns(data, schema)
        return data.select(names).cast(schema)  # string views to strings

    def delete(self, column: str, values: list[str], description: str, *, txn: str = "") -> None:
        """Delete rows whose `column` is one of `values` (a new version; history stays)."""
        if not values:
            return
        quoted = ", ".join("'" + v.replace("'", "''") + "'" for v in values)
        with self._guard("delete from"), self._newest() as table:
            table.delete(
                f"{column} IN ({quoted})",
                commit_properties=_commit_properties(description, txn),
                post_commithook_properties=_post_commit(),
            )
            version = int(table.version())
        note_head(self.path, version)

    def version(self) -> int | None:
        if not self.exists():
            return None
        with self._guard("read"), self._newest() as table:
            return int(table.version())

    @contextmanager
    def _guard(self, doing: str) -> Iterator[None]:
        """deltalake's and pyarrow's errors on a damaged table as one `StoreDamageError`."""
        from deltalake.exceptions import CommitFailedError, DeltaError

        try:
            yield
        except CommitFailedError:
            raise
        except (DeltaError, pa.ArrowException, OSError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StoreDamageError(
                "table-unreadable", self.path, f"cannot {doing} the table: {first}"
            ) from exc


def _read_columns(table: DeltaTable, names: list[str]) -> pa.Table:
    """The columns `names` that `table` stores (those it lacks are left for
    `_with_new_columns`)."""
    stored = set(table.schema().to_arrow().names)
    # The datafusion engine: the pyarrow one is deprecated and its dataset scan left native
    # threads behind that aborted the interpreter at exit now and then.
    return table.to_pyarrow_table(columns=[n for n in names if n in stored], engine="datafusion")


# What was made from a table's live data files, per (table, what), with the files it came
# from: key sets (`keys`), key -> value maps (`key_map`) and `present`'s key indexes (with
# the files in the index itself, keyindex.py).
_TABLE_KEYS: dict[tuple[str, str], tuple[frozenset[str], frozenset[str]]] = {}
_TABLE_MAPS: dict[tuple[str, str, str], tuple[frozenset[str], dict[str, str]]] = {}
_TABLE_INDEX: dict[tuple[str, str], KeyIndex] = {}


_K = TypeVar("_K")
_V = TypeVar("_V")


def _grown(
    cache: dict[_K, tuple[frozenset[str], _V]],
    key: _K,
    scan: TableScan,
    empty: _V,
    add: Callable[[_V, list[str]], _V],
) -> _V:
    """What `add` made from the live data files of `scan`: the last one made for `key`
    extended by the files added since (a table only appended to never rereads a file; one
    that lost a file, by a delete, a roll-back or a compaction, is read again whole).
    `add` returns a new value and leaves the one it is given as it is."""
    live = frozenset(scan.live)
    last = cache.get(key)
    if last is not None and last[0] == live:
        return last[1]
    if last is not None and last[0] <= live:
        base, new = last[1], live - last[0]
    else:
        base, new = empty, live
    value = add(base, sorted(new))
    cache[key] = (live, value)
    return value


def _live_keys(table: StorePath, scan: TableScan, column: str) -> frozenset[str]:
    """The values of `column` in the live data files of `scan`."""

    def add(keys: frozenset[str], names: list[str]) -> frozenset[str]:
        return keys.union(*(_file_keys(table / name, column) for name in names))

    return _grown(_TABLE_KEYS, (str(table), column), scan, frozenset(), add)


def _live_index(
    table: StorePath, scan: TableScan, column: str, own: KeyIndex | None = None
) -> tuple[KeyIndex, bool]:
    """The ids of `column` in the live data files of `scan` (keyindex.py), and whether they
    rest on `own` (a Table's index with the rows it wrote itself, never read back): `own`,
    else the index this process made, else the one kept in the store's cache, while every
    file it names is still live, extended by the files added since; else made from every
    live file. Written to the cache once SAVE_AFTER files (or SAVE_IDS ids) came since it
    was last written; kept for the process unless it rests on `own`."""
    key = (str(table), column)
    live = frozenset(scan.live)
    mine = own is not None and own.files <= live
    last = own if mine else _TABLE_INDEX.get(key)
    if last is None or not last.files <= live:
        last = load_index(table, column)
        if last is None or not last.files <= live:
            last = KeyIndex()  # nothing to build on
    if last.files != live:
        new = sorted(live - last.files)
        last = last.grown(new, (_file_column(table / name, column) for name in new))
    if last.due:
        last = save_index(table, column, last)
    if not mine:
        _TABLE_INDEX[key] = last
    return last, mine


def _live_map(table: StorePath, scan: TableScan, key: str, value: str) -> dict[str, str]:
    """`key` -> `value` over the live data files of `scan`."""

    def add(pairs: dict[str, str], names: list[str]) -> dict[str, str]:
        grown = dict(pairs)
        for name in names:
            grown.update(_file_pairs(table / name, key, value))
        return grown

    return _grown(_TABLE_MAPS, (str(table), key, value), scan, {}, add)


def _read_file(path: StorePath, columns: list[str]) -> pa.Table:
    """Those of `columns` one data file has (a file written before a column was added lacks
    it); a file that does not read is the fault `table-file-corrupt`."""
    import pyarrow.parquet as pq

    try:
        parquet = pq.ParquetFile(parquet_input(path))
        stored = [n for n in columns if n in parquet.schema_arrow.names]
        return parquet.read(columns=stored)
    except Exception as exc:  # any failure to read it is the fault
        raise StoreDamageError(
            "table-file-corrupt", path, f"does not read as parquet: {exc}"
        ) from exc


def _file_rows(path: StorePath, schema: pa.Schema) -> pa.Table:
    """One data file's rows in `schema` (columns added after it was written read as null)."""
    data = _read_file(path, schema.names)
    return _with_new_columns(data, schema).select(schema.names).cast(schema)


def _file_column(path: StorePath, column: str) -> pa.Array:
    """`column` of one data file as strings (empty where the file predates the column)."""
    data = _read_file(path, [column])
    if column not in data.column_names:
        return pa.array([], pa.string())
    values = data.column(column)
    if values.type != pa.string():  # a cast imports pyarrow.compute: only where needed
        values = values.cast(pa.string())
    return values.combine_chunks()


def _file_pairs(path: StorePath, key: str, value: str) -> dict[str, str]:
    data = _read_file(path, [key, value])
    if data.num_columns < 2:
        return {}
    return _pairs(data, key, value)


def _pairs(table: pa.Table, key: str, value: str) -> dict[str, str]:
    return {
        str(k): str(v)
        for k, v in zip(table.column(key).to_pylist(), table.column(value).to_pylist(), strict=True)
        if k is not None and v is not None
    }


def _file_keys(path: StorePath, column: str) -> set[str]:
    """The values of `column` in one data file (none where the file predates the column)."""
    data = _read_file(path, [column])
    if column not in data.column_names:
        return set()
    return {str(v) for v in data.column(column).to_pylist() if v is not None}


def _with_new_columns(data: pa.Table, schema: pa.Schema) -> pa.Table:
    """Nullable columns added to the schema after the table was written read as nulls."""
    for f in schema:
        if f.name not in data.column_names and f.nullable:
            data = data.append_column(f.name, pa.nulls(data.num_rows, f.type))
    return data


def _conformed(data: pa.Table, schema: pa.Schema) -> pa.Table:
    """`data`'s columns of `schema`, in its order and types."""
    return data.select(schema.names).cast(schema)


def _commit_properties(description: str, txn: str = "", retries: int | None = None) -> Any:
    from deltalake import CommitProperties

    meta = {"terrainlog.operation": description}
    if txn:
        meta["terrainlog.txn"] = txn
    if retries is None:
        return CommitProperties(custom_metadata=meta)
    return CommitProperties(custom_metadata=meta, max_commit_retries=retries)


def _post_commit() -> Any:
    """What deltalake does after each of the store's commits: a checkpoint every 100 versions
    (its default), never the removal of old commit files (`cleanup_expired_logs`): a
    version a dataset pins must stay readable however old (store/maintenance.py removes
    only data files, and keeps those of pinned versions)."""
    from deltalake import PostCommitHookProperties

    return PostCommitHookProperties(create_checkpoint=True, cleanup_expired_logs=False)
