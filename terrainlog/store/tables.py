"""The store's Delta Lake tables and their schemas.

Each `Table` keeps one deltalake handle at the newest version and brings it up to date by
reading only the commits it has not seen (`update_incremental`), instead of loading the whole
log for every append, read and version check. The values of a key column (`Table.keys`,
what commits check new rows against) come from the table's live data files, kept per process
and extended by the files added since: a data file never changes once written.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pyarrow as pa
from deltalake import DeltaTable, write_deltalake

from terrainlog.store.damage import (
    StoreDamageError,
    TableScan,
    note_head,
    parquet_input,
    raise_first,
    read_head,
    scan_newest,
    scan_table,
)
from terrainlog.store.files import StorePath, delta_location

__all__ = ["LABELS_SCHEMA", "LOGS_SCHEMA", "RUNS_SCHEMA", "SEGMENTS_SCHEMA", "Table"]

APPEND_ATTEMPTS = 12  # commits lost to concurrent writers before an append gives up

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
        self._handle_lock = threading.RLock()  # one thread at a time uses the handle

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
            newest = scan_newest(self.path)
            origin = self._origin()
            stale = handle is None or origin != self._handle_origin or newest is None
            with self._guard("read"):
                if stale or handle is None or handle.version() > (newest or 0):
                    handle = self.delta()
                else:
                    handle.update_incremental()
            self._handle, self._handle_origin = handle, origin
            try:
                yield handle
            except BaseException:
                self._handle = None
                raise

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
        scan = scan_table(self.path)
        raise_first(scan.faults)
        if scan.deletion_vectors:  # rows hidden by a vector: only deltalake knows which
            table = self.read(columns=[column])
            return frozenset(str(v) for v in table.column(column).to_pylist() if v is not None)
        return _live_keys(self.path, scan, column)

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
        newest = scan_newest(self.path)
        if newest is not None:
            note_head(self.path, newest)

    def check(self, version: int | None = None) -> None:
        """Raise `StoreDamageError` for the first fault a read of `version` would meet."""
        raise_first(scan_table(self.path, upto=version).faults)

    def append(self, rows: list[dict[str, Any]], description: str, *, txn: str = "") -> int:
        """Append rows in one commit, retrying when another writer took the version first;
        returns the new table version."""
        from deltalake.exceptions import CommitFailedError

        data = pa.Table.from_pylist(rows, schema=self.schema)
        if not self.exists():
            return self._create(data, description, txn)
        self.check()  # never write onto a damaged log (a lost head would be re-made)
        for attempt in range(APPEND_ATTEMPTS):
            try:
                with self._newest() as handle:
                    with self._guard("append to"):
                        stored = set(handle.schema().to_arrow().names)
                    write_deltalake(
                        handle,
                        data,
                        mode="append",
                        schema_mode=None if set(self.schema.names) <= stored else "merge",
                        commit_properties=_commit_properties(description, txn),
                    )
                    version = int(handle.version())  # the handle moved to its own commit
                break
            except CommitFailedError:
                if attempt == APPEND_ATTEMPTS - 1:
                    raise
                time.sleep(min(1.0, 0.02 * 2**attempt) * (0.5 + random.random()))
        note_head(self.path, version)
        return version

    def _create(self, data: pa.Table, description: str, txn: str) -> int:
        """The table's first commit (or an append, where another writer made it first)."""
        write_deltalake(
            self.uri,
            data,
            storage_options=self.storage_options,
            mode="append",
            commit_properties=_commit_properties(description, txn),
        )
        with self._guard("read"), self._newest() as handle:
            version = int(handle.version())
        note_head(self.path, version)
        return version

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
                f"{column} IN ({quoted})", commit_properties=_commit_properties(description, txn)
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


# The last key set made per (table, column), with the live data files it came from.
_TABLE_KEYS: dict[tuple[str, str], tuple[frozenset[str], frozenset[str]]] = {}


def _live_keys(table: StorePath, scan: TableScan, column: str) -> frozenset[str]:
    """The values of `column` in the live data files of `scan`: the last set made for this
    table plus the files added since (a table only appended to never rereads a file; one
    that lost a file, by a delete or a roll-back, is read again whole)."""
    live = frozenset(scan.live)
    last = _TABLE_KEYS.get((str(table), column))
    if last is not None and last[0] == live:
        return last[1]
    if last is not None and last[0] <= live:
        keys, new = set(last[1]), live - last[0]
    else:
        keys, new = set(), live
    for name in new:
        keys |= _file_keys(table / name, column)
    frozen = frozenset(keys)
    _TABLE_KEYS[(str(table), column)] = (live, frozen)
    return frozen


def _file_keys(path: StorePath, column: str) -> set[str]:
    """The values of `column` in one data file (none where the file predates the column)."""
    import pyarrow.parquet as pq

    try:
        parquet = pq.ParquetFile(parquet_input(path))
        if column not in parquet.schema_arrow.names:
            return set()
        values = parquet.read(columns=[column]).column(column).to_pylist()
    except Exception as exc:  # any failure to read it is the fault
        raise StoreDamageError(
            "table-file-corrupt", path, f"does not read as parquet: {exc}"
        ) from exc
    return {str(v) for v in values if v is not None}


def _with_new_columns(data: pa.Table, schema: pa.Schema) -> pa.Table:
    """Nullable columns added to the schema after the table was written read as nulls."""
    for f in schema:
        if f.name not in data.column_names and f.nullable:
            data = data.append_column(f.name, pa.nulls(data.num_rows, f.type))
    return data


def _commit_properties(description: str, txn: str = "") -> Any:
    from deltalake import CommitProperties

    meta = {"terrainlog.operation": description}
    if txn:
        meta["terrainlog.txn"] = txn
    return CommitProperties(custom_metadata=meta)
