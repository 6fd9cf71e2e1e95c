"""The ingest run: many logs in parallel into the store, each one all or nothing."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable, Container, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import pyarrow as pa

import terrainlog
from terrainlog.engine import Engine, LocalEngine
from terrainlog.errors import SourceError, TerrainlogError
from terrainlog.ingest.normalise import normalise
from terrainlog.ingest.readers import ReadResult, read_log
from terrainlog.ingest.sources import SourceLog, check_regular, run_key
from terrainlog.profiles import Profile
from terrainlog.store import StagedLog, Store, hash_file, stage_copy, start_writeback
from terrainlog.store.keyindex import KeyIndex
from terrainlog.store.store import segments_table

__all__ = [
    "IngestStats",
    "LogOutcome",
    "PackedLog",
    "StoredIds",
    "StoredLogs",
    "choose_jobs",
    "ingest",
    "log_id_of",
    "prepare",
    "prepare_packed",
    "source_labels",
    "terrain_without_reading",
    "unpack",
]

COMMIT_EVERY = 32  # logs per Delta commit: a killed run keeps what it committed so far
# While a batch commits, the next one may grow to this many logs before the reading waits.
COMMIT_AT_MOST = 4 * COMMIT_EVERY
# The first batch goes as soon as this many logs are staged: its commit, which pays for the
# tables' first reads and writes, then runs beside the reading instead of after it.
FIRST_COMMIT = 8
BYTES_PER_WORKER = 16 << 20  # source bytes that pay for a worker process (forked: ~20 ms)
# An ingest's workers are forked from this process (its imports done, no thread of its own
# started yet): the child only reads and stages, never touches Delta Lake's runtime, and
# leaves by os._exit. A fork server would cost each worker a second of imports.
START_METHOD = "fork"
MAX_AUTO_JOBS = 8
# Logs read at once by threads of an in-process ingest on two cores or more: the reading's
# parse, hashing, resampling and compression release the GIL, so two overlap on two cores.
READ_THREADS = 2


@dataclass
class LogOutcome:
    name: str
    path: str
    status: Literal["ingested", "unchanged", "failed"]
    log_id: str | None = None
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    channels: list[str] = field(default_factory=list)
    samples: int = 0
    source_samples: int = 0
    segments: int = 0
    duration_s: float = 0.0
    seconds: float = 0.0
    meta: dict[str, str] = field(default_factory=dict)
    labels: list[str] = field(default_factory=list)  # the source labels (terrains) it carries

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def log_id_of(profile: Profile, files: list[tuple[str, str]]) -> str:
    """Same profile and same bytes give the same id, wherever the files lie."""
    text = "\n".join(["terrainlog-log-1", profile.sha256, *(f"{n}:{s}" for n, s in files)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class StoredIds(Container[str]):
    """Which log ids a store held when an ingest started: what a task asks (`prepare`), as
    the logs table's key index of that moment; what a worker process gets of `StoredLogs`."""

    def __init__(self, ids: KeyIndex) -> None:
        self._ids = ids

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and bool(self._ids.present([key]))


class StoredLogs(Mapping[str, "str | None"]):
    """The logs a store holds when an ingest starts: log id -> terrain. Whether an id is
    there comes from the logs table's key index as of that moment (`Table.key_index`), so
    an ingest of new logs never reads the table; the terrains are read once, at the first
    id found there (a run over logs stored already), by the ingest's own process. Pickled
    (for worker processes) as the ids alone (`StoredIds`): a task only asks whether a log is
    stored, and a forked worker must not read a Delta table."""

    def __init__(self, store: Store) -> None:
        self._table = store.logs
        self._ids = store.logs.key_index("log_id")
        self._terrains: dict[str, str | None] | None = None

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and bool(self._ids.present([key]))

    def __getitem__(self, key: str) -> str | None:
        if key not in self:
            raise KeyError(key)
        return self._read().get(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._read())

    def __len__(self) -> int:
        return len(self._read())

    def _read(self) -> dict[str, str | None]:
        """The stored logs' terrains (those among the ids of the snapshot)."""
        if self._terrains is None:
            table = self._table.read(columns=["log_id", "terrain"])
            ids = table.column("log_id").to_pylist()
            there = self._ids.present(ids)
            terrains = table.column("terrain").to_pylist()
            self._terrains = {i: t for i, t in zip(ids, terrains, strict=True) if i in there}
        return self._terrains

    def __reduce__(self) -> tuple[Any, ...]:
        return (StoredIds, (self._ids,))


def _relative(log: SourceLog, path: Path) -> str:
    return path.name if log.kind != "rosbag2" else str(path.relative_to(log.path))


def prepare(
    log: SourceLog,
    profile: Profile,
    staging: Path,
    known: Container[str],
    viewer_topics: bool,
) -> tuple[LogOutcome, StagedLog | None]:
    """Worker side: hash and stage one log's sources, normalise it, build its row. A log
    `known` holds already is only "unchanged" (`ingest` adds what its terrain note says)."""
    started = time.perf_counter()
    outcome = LogOutcome(name=log.name, path=str(log.path), status="failed")
    folder = staging / f"{run_key(log.name)}-{uuid.uuid4().hex[:8]}"  # names may repeat
    try:
        files = log.files()
        check_regular(files)  # a FIFO or a link into /proc in a run: named, never opened
        missing = [p for p in files if not p.exists()]
        if missing:
            raise SourceError(missing[0], "a link to a file that does not exist")
        seen = [_identity(p) for p in files]
        hashes = [hash_file(p) for p in files]
        named = [(_relative(log, p), sha) for p, (sha, _) in zip(files, hashes, strict=True)]
        log_id = outcome.log_id = log_id_of(profile, named)
        if log_id in known:
            outcome.status = "unchanged"
            return outcome, None
        folder.mkdir(parents=True)  # only for a log to stage: removing folders is not free
        staged: list[tuple[Path, str]] = []
        for i, (p, (sha, _)) in enumerate(zip(files, hashes, strict=True)):
            dst = folder / f"source-{i}"
            stage_copy(p, dst)  # a reflink where the filesystem has them, else a kernel copy
            if _identity(p) != seen[i]:
                raise SourceError(p, "the file changed while it was being ingested; try again")
            staged.append((dst, sha))
        read = read_log(log, profile, folder)
        labels = source_labels(read)  # before normalise consumes the series
        meta = {g: log.groups[g] for g in profile.meta_groups if g in log.groups}
        out = folder / "normalised.mcap"
        source_sha = hashlib.sha256("\n".join(f"{n}:{s}" for n, s in named).encode()).hexdigest()
        result = normalise(
            read,
            profile,
            log.path,
            out,
            source_meta={
                "kind": log.kind,
                "path": str(log.path),
                "sha256": source_sha,
                "files": json.dumps([{"path": n, "sha256": s} for n, s in named]),
            },
            log_meta={
                "log_id": log_id,
                "name": log.name,
                "terrain": read.terrain or "",
                "meta": json.dumps(meta, sort_keys=True),
            },
            viewer_topics=viewer_topics,
        )
        sha, size = hash_file(out)
        start_writeback(out)  # on disk by the batch's sync, while the next log is read
        staged.append((out, sha))
        row = {
            "log_id": log_id,
            "name": log.name,
            "source_kind": log.kind,
            "source_path": str(log.path),
            "source_sha256": source_sha,
            "source_files": [
                {"path": n, "sha256": s, "bytes": b}
                for (n, s), (_, b) in zip(named, hashes, strict=True)
            ],
            "profile": profile.name,
            "profile_sha256": profile.sha256,
            "robot": profile.robot,
            "start_ns": result.clock.start_ns,
            "duration_s": result.clock.duration_s,
            "rate_hz": result.clock.rate_hz,
            "sample_count": result.clock.count,
            "channels": [c.channel for c in result.channels],
            "channel_stats": [dict(vars(c)) for c in result.channels],  # flat: no asdict
            "terrain": read.terrain,
            "object_sha256": sha,
            "object_bytes": size,
            "terrainlog_version": terrainlog.__version__,
            "ingested_at": datetime.now(UTC),
            "warnings": result.warnings,
            "meta": meta,
        }
        outcome.status = "ingested"
        outcome.warnings = result.warnings
        outcome.channels = [c.channel for c in result.channels]
        outcome.samples = result.clock.count
        outcome.source_samples = sum(c.source_samples for c in result.channels)
        outcome.duration_s = result.clock.duration_s
        outcome.segments = len(result.segments)
        outcome.meta = meta
        outcome.labels = labels
        segments = segments_table(result.segments)
        return outcome, StagedLog(row=row, objects=staged, segments=segments, folder=folder)
    except TerrainlogError as exc:
        message = str(exc)  # every error names the log's file; some only know their field
        outcome.error = message if str(log.path) in message else f"{log.path}: {message}"
        return outcome, None
    except Exception as exc:  # a reader bug must not take the other logs down
        outcome.error = f"{log.path}: unexpected {type(exc).__name__}: {exc}"
        return outcome, None
    finally:
        outcome.seconds = time.perf_counter() - started


def _identity(path: Path) -> tuple[int, int, int, int]:
    """What says a file is unchanged between hashing and staging it: device, inode, size and
    modification time (a changed source would leave a staged copy that is not its hash)."""
    st = path.stat()
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def terrain_without_reading(log: SourceLog, profile: Profile) -> str | None:
    """The terrain a log gets from its file names or folder (None where only reading the
    files would tell, e.g. a terrain column)."""
    spec = profile.terrain
    if spec.column is not None and _has_column(log, spec.column_file, spec.column):
        return None
    if spec.group is not None and log.groups.get(spec.group):
        return spec.normalise(log.groups[spec.group])
    return spec.normalise(log.path.name) if spec.from_folder else None


def _has_column(log: SourceLog, role: str | None, column: str) -> bool:
    """Whether the header of a log's CSV file of `role` names `column` (True when unsure)."""
    path = log.roles.get(role or "")
    if path is None:
        return False
    try:
        with path.open(newline="") as f:
            return column in next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return True


def _note_other_terrain(outcome: LogOutcome, stored: str | None, here: str | None) -> None:
    """Say so when the same bytes come again under another terrain: the stored log keeps its
    terrain, since a log's id is the profile and its files' names and bytes, not its folder."""
    if here is not None and here != stored:
        outcome.warnings.append(
            f"the same files as stored log {outcome.log_id} (terrain {stored or '-'}); the "
            f"terrain {here} they carry here is not recorded: a log's id comes from the "
            "profile and its files' names and bytes, not from the folder they lie in"
        )


def _note_twice(outcome: LogOutcome, first: str) -> None:
    """A log whose files this ingest already staged from another place: stored once."""
    outcome.status = "unchanged"
    outcome.warnings.append(
        f"the same files as {first} (log {outcome.log_id}), already ingested by this run: "
        "stored once"
    )


def source_labels(read: ReadResult) -> list[str]:
    """The terrain labels a log carries: its terrain and its per-row labels."""
    labels = {read.terrain} if read.terrain else set()
    for series in read.series:
        if series.categorical and series.labels:
            labels |= {label for label in series.labels if label}
    return sorted(labels)


def _admit(store: Store, outcome: LogOutcome, staged: StagedLog, strict: bool) -> bool:
    """Meet the log's labels with the store's taxonomy: add them (and say so) or, strict,
    fail the log. Returns whether the log may land."""
    from terrainlog.labels.taxonomy import admit_labels, taxonomy_path

    try:
        added = admit_labels(
            store, outcome.labels, strict=strict, source=f"log {outcome.name} ({outcome.path})"
        )
    except TerrainlogError as exc:
        outcome.status = "failed"
        outcome.error = str(exc)
        return False
    if added:
        note = f"labels not in the taxonomy, added to {taxonomy_path(store)}: {', '.join(added)}"
        outcome.warnings.append(note)
        if staged.row["warnings"] is not outcome.warnings:  # pickled apart by a worker
            staged.row["warnings"].append(note)
    return True


def usable_cores() -> int:
    """The cores this process may run on (its affinity, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _source_bytes(logs: list[SourceLog]) -> int:
    total = 0
    for log in logs:
        for path in log.files():
            try:
                total += path.stat().st_size
            except OSError:
                continue  # the reader names a file that went missing
    return total


def choose_jobs(
    logs: list[SourceLog], requested: int | None = None, *, cores: int | None = None
) -> int:
    """How many processes read `logs`: `requested` where given (never more than the logs),
    else from the work and the cores. One log runs in-process; otherwise one worker per
    core, per log and per BYTES_PER_WORKER of sources, whichever is least (a few small logs
    run in-process, in threads: `ingest`'s `threads`)."""
    if requested is not None:
        return max(1, min(requested, len(logs)))
    cores = usable_cores() if cores is None else cores
    if len(logs) <= 1:
        return 1
    by_work = max(1, _source_bytes(logs) // BYTES_PER_WORKER)
    return int(min(cores, len(logs), by_work, MAX_AUTO_JOBS))


@dataclass
class PackedLog:
    """A staged log as bytes: what a task on another machine sends the driver, which stages
    the files itself (a worker cannot write into the driver's staging folder)."""

    row: dict[str, Any]
    files: list[tuple[str, bytes, str]]  # (staged name, bytes, sha256)
    segments: pa.Table

    @property
    def size(self) -> int:
        return sum(len(data) for _, data, _ in self.files)


def prepare_packed(
    log: SourceLog, profile: Profile, known: Container[str], viewer_topics: bool
) -> tuple[LogOutcome, PackedLog | None]:
    """Task side of an engine without shared files: `prepare` into a private temporary
    folder, the staged files returned as bytes. A task killed midway leaves only that folder,
    outside the store, and nothing the driver will commit."""
    with tempfile.TemporaryDirectory(prefix="terrainlog-task-") as scratch:
        outcome, staged = prepare(log, profile, Path(scratch), known, viewer_topics)
        if staged is None:
            return outcome, None
        files = [(path.name, path.read_bytes(), sha) for path, sha in staged.objects]
        return outcome, PackedLog(row=staged.row, files=files, segments=staged.segments)


def unpack(
    outcome: LogOutcome, packed: PackedLog | None, staging: Path
) -> tuple[LogOutcome, StagedLog | None]:
    """Driver side: write a packed log's files into `staging`, each checked against the
    sha256 the task computed (a log whose bytes arrived changed fails)."""
    if packed is None:
        return outcome, None
    folder = staging / f"{run_key(outcome.name)}-{uuid.uuid4().hex[:8]}"
    folder.mkdir(parents=True)
    objects: list[tuple[Path, str]] = []
    for name, data, sha in packed.files:
        if hashlib.sha256(data).hexdigest() != sha:
            outcome.status = "failed"
            outcome.error = f"{outcome.path}: {name} arrived from its task with other bytes"
            return outcome, None
        (folder / name).write_bytes(data)
        objects.append((folder / name, sha))
    return outcome, StagedLog(
        row=packed.row, objects=objects, segments=packed.segments, folder=folder
    )


@dataclass
class IngestStats:
    """Where an ingest's time went on the driver: each batch commit's seconds and logs, and
    the bytes tasks sent back (engines without shared files)."""

    commit_seconds: list[float] = field(default_factory=list)
    commit_logs: list[int] = field(default_factory=list)
    bytes_received: int = 0
    unpack_seconds: float = 0.0


def _maintain_tables(store: Store) -> None:
    """After an ingest's commits: the tables it appended to compacted where that is due
    (`maintain_if_due`: their last scans say, no I/O otherwise), so that a store grown by
    ingests keeps few files per table, as one grown by labelling does."""
    from terrainlog.store.maintenance import maintain_if_due

    for table in (store.segments, store.labels, store.logs):
        maintain_if_due(store, table)


class _Committer:
    """Commits batches of staged logs in a thread of its own while the caller reads the next
    logs, so that a batch's sync and Delta commits overlap that work. One batch at a time, in
    the order given: `submit` first waits for the batch before (and raises its error), which
    the caller avoids by asking `idle` first."""

    def __init__(self, store: Store, stats: IngestStats, outcomes: list[LogOutcome]) -> None:
        self.store = store
        self.stats = stats
        self.outcomes = outcomes
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="terrainlog-commit")
        self._running: Future[list[str]] | None = None
        self._batch: list[StagedLog] = []
        self._warmed = False
        self.first = True  # no batch submitted yet
        self.committed = 0  # logs committed by this ingest

    def warm(self) -> None:
        """Once, when the first log is staged: load the key indexes that the first commit
        looks its ids up in (`Table.present`) and the tables' Delta handles in the commit
        thread, beside the reading of the next logs; in a large store that is most of a
        first commit's work."""
        if not self._warmed and self._running is None:
            self._warmed = True
            self._running = self._pool.submit(self._warm)

    def _warm(self) -> list[str]:
        keys = {"logs": "log_id", "segments": "segment_id", "labels": "event_id"}
        try:
            for name, column in keys.items():
                table = getattr(self.store, name)
                table.present(column, [""])
                table.version()  # its Delta handle loaded (the log since the last checkpoint)
        except Exception:  # the commit reads them again, and that error is the one to see
            pass
        return []

    def idle(self) -> bool:
        """Whether no batch is committing (one that finished is collected by `submit`)."""
        return self._running is None or self._running.done()

    def submit(self, batch: list[StagedLog]) -> None:
        self.wait()
        self.first = False
        self._batch = batch
        self._running = self._pool.submit(self._commit, batch)

    def wait(self) -> None:
        """Wait for the batch in flight; mark its logs that a concurrent run committed first."""
        if self._running is None:
            return
        running, self._running = self._running, None
        committed = set(running.result())
        mine = {s.row["log_id"] for s in self._batch}
        for o in self.outcomes:
            if o.status == "ingested" and o.log_id in mine and o.log_id not in committed:
                o.status = "unchanged"

    def close(self, *, quiet: bool = False) -> None:
        """Wait for the batch in flight and stop the thread; `quiet`: its error unraised."""
        try:
            self.wait()
        except Exception:
            if not quiet:
                raise
        finally:
            self._pool.shutdown(wait=True)

    def _commit(self, batch: list[StagedLog]) -> list[str]:
        started = time.perf_counter()
        committed = self.store.commit_logs(batch, f"ingest {len(batch)} logs")
        self.committed += len(committed)
        for staged in batch:  # what is left there: spilled series, copies already stored
            if staged.folder is not None:
                shutil.rmtree(staged.folder, ignore_errors=True)
        self.stats.commit_seconds.append(time.perf_counter() - started)
        self.stats.commit_logs.append(len(batch))
        return committed


def ingest(
    store: Store,
    logs: list[SourceLog],
    profile: Profile,
    *,
    jobs: int | None = 1,
    engine: Engine | None = None,
    viewer_topics: bool = False,
    strict_labels: bool = False,
    on_done: Callable[[LogOutcome], None] | None = None,
    stats: IngestStats | None = None,
    threads: int | None = None,
) -> list[LogOutcome]:
    """Ingest `logs`; failures are reported in the outcomes, good logs still land.

    Source labels (terrains) outside the store's taxonomy are added to it, with a warning on
    the log; with `strict_labels` such a log fails naming the labels and the taxonomy file.
    Each log is one task of `engine` (default: a local pool of `jobs` processes). `jobs` None
    chooses from the work and the cores (`choose_jobs`; the CLI's default); the library's
    default stays 1, so that a script never starts processes it did not ask for. One local
    job reads `threads` logs at a time in threads of this process (None: READ_THREADS where
    it has two cores or more, else 1). With more than one local job the logs are read in
    worker processes forked from this one (START_METHOD). Tasks of an engine whose workers do not
    share this machine's files (Ray) send the staged files back as bytes; this process alone
    stages and commits them. Logs are committed in batches of COMMIT_EVERY or more, each in a
    thread beside the reading of the next ones (a batch grows while the one before still
    commits, up to COMMIT_AT_MOST; the first goes at FIRST_COMMIT); a batch that fails stops
    the ingest with its error, and the batches before it stay committed. Then the tables it
    appended to are compacted where that is due (`store.maintenance.maintain_if_due`).
    """
    engine = engine or LocalEngine(choose_jobs(logs, jobs), start_method=START_METHOD)
    if threads is None:
        threads = READ_THREADS if usable_cores() >= 2 else 1
    if isinstance(engine, LocalEngine):
        engine = engine.threaded(threads)
    stats = stats or IngestStats()
    known = StoredLogs(store)
    outcomes: list[LogOutcome] = []
    pending: list[StagedLog] = []
    committer = _Committer(store, stats, outcomes)
    staged_at: dict[str, str] = {}  # log id -> the path it was first staged from, this run

    def collect(outcome: LogOutcome, staged: StagedLog | None, log: SourceLog) -> None:
        stored_as = outcome.log_id if outcome.status == "unchanged" else None
        if stored_as is not None and stored_as in known:  # stored before this ingest
            _note_other_terrain(outcome, known[stored_as], terrain_without_reading(log, profile))
        outcomes.append(outcome)
        if staged is not None and staged.row["log_id"] in staged_at:
            _note_twice(outcome, staged_at[staged.row["log_id"]])
            staged = None
        if staged is not None and not _admit(store, outcome, staged, strict_labels):
            staged = None
        if staged is not None:
            committer.warm()
            staged_at[staged.row["log_id"]] = outcome.path
            pending.append(staged)
            enough = min(FIRST_COMMIT, COMMIT_EVERY) if committer.first else COMMIT_EVERY
            if len(pending) >= enough and (committer.idle() or len(pending) >= COMMIT_AT_MOST):
                committer.submit(pending[:])
                pending.clear()
        if on_done is not None:
            on_done(outcome)

    with store.staging() as staging:
        try:
            if engine.shares_files:
                for position, (outcome, staged) in engine.map(
                    prepare, logs, (profile, staging, known, viewer_topics)
                ):
                    collect(outcome, staged, logs[position])
            else:
                for position, (outcome, packed) in engine.map(
                    prepare_packed, logs, (profile, known, viewer_topics)
                ):
                    started = time.perf_counter()
                    stats.bytes_received += packed.size if packed else 0
                    collect(*unpack(outcome, packed, staging), logs[position])
                    stats.unpack_seconds += time.perf_counter() - started
            if pending:
                committer.submit(pending[:])
        except BaseException:
            committer.close(quiet=True)  # the error to see is this one, not a commit's
            raise
        committer.close()  # before the staging folder goes: a commit may be moving it
    if committer.committed:
        _maintain_tables(store)
    order = {str(log.path) + log.name: i for i, log in enumerate(logs)}
    outcomes.sort(key=lambda o: order.get(o.path + o.name, 0))
    return outcomes
