"""`terrainlog store verify` and `terrainlog store log`: is the store whole, and how it grew.

Every fault is a `Fault`: a string `code: message` with its `code` and the file it concerns.
The codes:

| code | what is wrong |
|---|---|
| `store-meta-corrupt` | `terrainlog-store.json` does not read or names no format |
| `journal-corrupt` | a journal entry does not read (recovery cannot tell what to undo) |
| `journal-invalid` | an entry the store cannot have written (paths outside it, rows not its own) |
| `journal-quarantined` | an entry set aside in journal/quarantine/, waiting for a person |
| `path-outside` | a store folder is a symbolic link, or an object is named by no sha256 |
| `writer-leftover` | staging or journal files a writer left (recovery had not run) |
| `table-commit-missing` | a version's commit file is gone (also the newest, by mark or seal) |
| `table-head-corrupt` | a head mark or its seal is not what the store writes |
| `table-head-mismatch` | the commit a head seal names is not the one that was made (replaced) |
| `table-commit-corrupt` | a commit file is empty, junk or truncated |
| `table-checkpoint-corrupt` | a checkpoint parquet does not read |
| `table-file-missing` | a data file a version names is gone |
| `table-file-corrupt` | a data file's size, parquet or row count is not what its commit says |
| `table-unreadable` | deltalake cannot read a table for another reason |
| `object-missing` | an object a row names is not in objects/ |
| `object-mismatch` | an object has another size than its row says, or holds another log |
| `object-corrupt` | an object's bytes do not hash to its name, or its normalised file is damaged |
| `object-orphan` | an object no row names |
| `segment-duplicate` | segment ids repeated |
| `segment-orphan`, `segment-outside` | a segment pointing at no log, or outside its log |
| `label-duplicate` | label event ids repeated |
| `label-orphan` | label events pointing at no segment |
| `span-duplicate`, `span-orphan` | span ids repeated; a span of no log, or an undo of no span |
| `span-outside`, `span-label-missing` | a span outside its log; label events it names are gone |
| `cache-corrupt` | a derived cache (cache/columnar/, cache/datasets/): torn, stale, or of nothing |
| `taxonomy-corrupt` | `taxonomy.yaml` does not load (not UTF-8, unsafe YAML, not a taxonomy) |
| `claims-corrupt` | something under ui/claims/ that is not a claim file of the label UI |
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from deltalake import DeltaTable

from terrainlog.errors import TerrainlogError
from terrainlog.normalized.cache import cache_problems, load_cache
from terrainlog.store.damage import Fault, StoreDamageError, scan_table
from terrainlog.store.files import BucketPath, StorePath, delta_location, store_location
from terrainlog.store.journal import (
    QUARANTINE,
    journal_entries,
    journal_fault,
    quarantine_fault,
    quarantined,
    read_journal,
)
from terrainlog.store.objects import hash_file
from terrainlog.store.store import Store, read_marker

__all__ = ["Fault", "TableChange", "history", "verify", "verify_root"]

_SHA256 = re.compile(r"[0-9a-f]{64}")


def verify_root(
    root: str | StorePath,
    *,
    deep: bool = True,
    on_step: Callable[[int, int], None] | None = None,
    marker_only: bool = False,
) -> tuple[Store | None, list[Fault]]:
    """Open the store at `root` (a folder or an s3:// URI) without refusing damage, and list
    every fault; the store is None when its marker does not read (nothing else can be
    trusted then). `marker_only`: open it, check nothing else (the caller checks)."""
    root = store_location(root)
    try:
        read_marker(root)
    except StoreDamageError as exc:
        return None, [Fault(exc.code, exc.path, exc.problem)]
    store = Store(root)  # not `open`: verify is read-only, it never recovers nor applies
    if marker_only:
        return store, []
    return store, verify(store, deep=deep, on_step=on_step)


def verify(
    store: Store, *, deep: bool = True, on_step: Callable[[int, int], None] | None = None
) -> list[Fault]:
    """Every fault of the store, one each; an empty list means the store is whole.

    Reads every version's commit of every table and checks them against the data files
    (when `deep`, every data file is read as parquet); checks that every object a row names
    exists with the right size (and, when `deep`, the right sha256, that normalised files read
    with their CRCs and hold the log their row names), that no object is left without a row,
    that every segment lies inside an existing log, that every label event points at an
    existing segment, that ids are unique, and that no writer left staging or journal files.
    `on_step` is told (checks done, checks in all): one per table, then objects, rows, caches.
    """
    step = on_step or (lambda _done, _total: None)
    tables = store.table_paths()
    total = len(tables) + 3
    faults = _check_marker(store)
    faults += store.outside_faults()
    faults += _check_journals(store)
    unfinished_entries, unfinished = _unfinished(store)
    damaged: set[StorePath] = set()
    for number, table in enumerate(tables, 1):
        found = scan_table(table, deep=True).faults if deep else scan_table(table).faults
        faults += found
        if found:
            damaged.add(table)
        step(number, total)
    logs = _rows(store, "logs", damaged, faults)
    if logs is not None:
        faults += _check_objects(store, logs, deep, damaged, unfinished)
    step(len(tables) + 1, total)
    segments = _rows(store, "segments", damaged, faults)
    if logs is not None and segments is not None:
        faults += _check_segments(segments, logs)
    labels = _rows(store, "labels", damaged, faults)
    if segments is not None and labels is not None:
        faults += _check_labels(labels, segments)
    if logs is not None:
        faults += _check_spans(store, logs, labels, damaged)
    step(len(tables) + 2, total)
    faults += _check_caches(store, deep)
    faults += _check_index_caches(store)
    faults += _check_taxonomy(store)
    faults += _check_claims(store)
    for folder in ("tmp", "journal"):
        where = store.root / folder
        leftovers = sorted(p.name for p in where.iterdir()) if where.is_dir() else []
        leftovers = [name for name in leftovers if not (folder == "journal" and name == QUARANTINE)]
        if leftovers:
            placed = f", with the {len(unfinished)} objects it placed" if unfinished else ""
            undone = (
                f" (a transaction a writer did not finish{placed}: the next command that opens "
                "the store rolls it back or forward)"
                if folder == "journal" and unfinished_entries
                else ""
            )
            faults.append(
                Fault(
                    "writer-leftover",
                    store.root / folder,
                    f"{folder}/: left behind by a writer: {', '.join(leftovers)}{undone}",
                )
            )
    step(total, total)
    return faults


def _check_index_caches(store: Store) -> list[Fault]:
    """Dataset index caches (cache/datasets/, derived): each whole and the index of one of the
    store's dataset versions (the caches of S3 stores share one local folder: no orphans)."""
    from terrainlog.datasets.index_cache import store_cache_problems  # datasets sit above

    return [
        Fault(
            "cache-corrupt",
            path,
            f"dataset index cache {path.name[:16]}…: {problem}; remove the file (it is "
            "rebuilt on demand)",
        )
        for path, problem in store_cache_problems(store, orphans=not store.remote)
    ]


def _check_caches(store: Store, deep: bool) -> list[Fault]:
    """Columnar caches: each must belong to an object and match its manifest (hashes when
    `deep`, else only that the manifest reads)."""
    root = store.columnar_root
    faults: list[Fault] = []
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        if folder.name.startswith("."):
            continue  # a cache being written (recovery removes an abandoned one)
        sha = folder.name
        if not _SHA256.fullmatch(sha) or folder.is_symlink() or not folder.is_dir():
            faults.append(
                Fault("cache-corrupt", folder, "not a columnar cache folder (named by no sha256)")
            )
            continue
        if store.remote and store.objects.cached(sha) is None:
            continue  # the caches of S3 stores are shared: this one may be of another store
        source = _local_object(store, sha)
        if deep:
            problems = cache_problems(folder, source, sha)
        elif source is None:
            problems = ["the cache of an object that is not in the store"]
        else:
            problems = [] if load_cache(folder, source, sha) is not None else ["stale or torn"]
        faults += [
            Fault(
                "cache-corrupt",
                folder,
                f"columnar cache of {sha[:16]}…: {p}; remove the folder (it is rebuilt on demand)",
            )
            for p in problems
        ]
    return faults


def _check_marker(store: Store) -> list[Fault]:
    try:
        read_marker(store.root)
    except StoreDamageError as exc:
        return [Fault(exc.code, exc.path, exc.problem)]
    return []


def _check_journals(store: Store) -> list[Fault]:
    """Entries recovery would refuse (read and checked against the tables, never applied),
    and those set aside in journal/quarantine/."""
    faults = [f for j in journal_entries(store.root) if (f := journal_fault(store, j))]
    return faults + [quarantine_fault(entry) for entry in quarantined(store.root)]


def _check_taxonomy(store: Store) -> list[Fault]:
    from terrainlog.labels.taxonomy import TAXONOMY_FILE, TaxonomyError, load_taxonomy

    path = store.root / TAXONOMY_FILE
    if not (path.is_file() or (isinstance(path, Path) and path.is_symlink())):
        return []  # the builtin default serves
    try:
        load_taxonomy(path)
    except TaxonomyError as exc:
        return [
            Fault(
                "taxonomy-corrupt",
                path,
                f"the store's taxonomy does not load: {exc.field}: {exc.problem}",
            )
        ]
    return []


def _check_spans(
    store: Store,
    logs: list[dict[str, Any]],
    labels: list[dict[str, Any]] | None,
    damaged: set[StorePath],
) -> list[Fault]:
    """The rows of tables/spans (terrainlog.labels.spans owns the table and its checks)."""
    from terrainlog.labels.spans import span_faults, spans_table

    if spans_table(store).path in damaged:
        return []  # its table faults are listed
    return span_faults(store, logs, None if labels is None else {e["event_id"] for e in labels})


def _check_claims(store: Store) -> list[Fault]:
    from terrainlog.label_ui.claims import claim_problems

    return [
        Fault("claims-corrupt", path, f"not a claim of the label UI: {problem}; remove it")
        for path, problem in claim_problems(store.root)
    ]


def _rows(
    store: Store, name: str, damaged: set[StorePath], faults: list[Fault]
) -> list[dict[str, Any]] | None:
    """The rows of table `name`, or None when it is damaged (its faults are listed already,
    or, when deltalake still fails, one `table-unreadable`)."""
    table = getattr(store, name)
    if table.path in damaged:
        return None
    try:
        return list(table.read().to_pylist())
    except StoreDamageError as exc:
        faults.append(Fault(exc.code, exc.path, exc.problem))
        return None


def _wanted_objects(
    store: Store, logs: list[dict[str, Any]], damaged: set[StorePath]
) -> tuple[dict[str, tuple[str, int | None]], bool]:
    """sha256 -> (owner, size) of every object a row names; and whether every table that
    names objects could be read (orphans are only reported then)."""
    wanted: dict[str, tuple[str, int | None]] = {}
    for row in logs:
        wanted[row["object_sha256"]] = (f"log {row['log_id']} ({row['name']})", row["object_bytes"])
        for f in row["source_files"] or []:
            wanted.setdefault(
                f["sha256"], (f"source {f['path']} of log {row['log_id']}", f["bytes"])
            )
    if not store.runs.exists():
        return wanted, True
    if store.runs.path in damaged:
        return wanted, False
    try:
        runs = store.runs.read(columns=["run_id", "model_sha256", "predictions_sha256"])
    except StoreDamageError:
        return wanted, False
    for run in runs.to_pylist():
        wanted[run["model_sha256"]] = (f"the model of run {run['run_id']}", None)
        wanted[run["predictions_sha256"]] = (f"the predictions of run {run['run_id']}", None)
    return wanted, True


def _local_object(store: Store, sha: str) -> Path | None:
    """The object as a local file (a folder store's own, an S3 store's cached copy)."""
    if store.remote:
        return store.objects.cached(sha)
    path = store.objects.path_of(sha)
    return path if isinstance(path, Path) and path.is_file() else None


def _stored_objects(store: Store) -> dict[str, tuple[StorePath, int]]:
    """sha256 -> (path, size) of every file under objects/ (one listing on S3)."""
    found: dict[str, tuple[StorePath, int]] = {}
    for path in store.objects.root.rglob("*"):
        if isinstance(path, BucketPath) or path.is_file():
            found[path.parent.name + path.name] = (path, path.stat().st_size)
    return found


def _corrupt(store: Store, sha: str, path: StorePath) -> bool:
    """Whether the object's bytes hash to another name (on S3 the bytes downloaded afresh,
    kept as the cached copy when they are right)."""
    if isinstance(path, Path):
        return hash_file(path)[0] != sha
    try:
        store.objects.fetch(sha, fresh=True)
    except StoreDamageError as exc:
        return exc.code == "object-corrupt"
    return False


def _unfinished(store: Store) -> tuple[int, set[str]]:
    """The journal entries that recovery would finish or undo, and the objects they placed:
    part of a transaction in the journal (said in its `writer-leftover`), not orphans."""
    entries, placed = 0, set()
    for path in journal_entries(store.root):
        if journal_fault(store, path) is not None:
            continue  # refused: its objects are what they look like
        try:
            placed |= {str(sha) for sha in read_journal(path)["placed"]}
        except (OSError, StoreDamageError, KeyError, TypeError):
            continue  # finished meanwhile, or not readable (named by _check_journals)
        entries += 1
    return entries, placed


def _check_objects(
    store: Store,
    logs: list[dict[str, Any]],
    deep: bool,
    damaged: set[StorePath],
    unfinished: frozenset[str] | set[str] = frozenset(),
) -> list[Fault]:
    faults = []
    wanted, complete = _wanted_objects(store, logs, damaged)
    stored = _stored_objects(store)
    for sha, (owner, size) in sorted(wanted.items(), key=lambda item: str(item[0])):
        if not _SHA256.fullmatch(str(sha)):
            faults.append(
                Fault(
                    "path-outside",
                    store.objects.root,
                    f"{owner} names object {str(sha)[:80]!r}, which is not a sha256",
                )
            )
            continue
        path = store.objects.path_of(sha)
        if sha not in stored:
            faults.append(
                Fault("object-missing", path, f"object {sha[:16]}… of {owner} is missing")
            )
        elif size is not None and stored[sha][1] != size:
            faults.append(
                Fault(
                    "object-mismatch",
                    path,
                    f"object {sha[:16]}… of {owner} has {stored[sha][1]} bytes, "
                    f"the table says {size}",
                )
            )
        elif deep and _corrupt(store, sha, path):
            faults.append(
                Fault(
                    "object-corrupt",
                    path,
                    f"object {sha[:16]}… of {owner}: its bytes do not hash to its name",
                )
            )
    if complete:
        for sha, (path, _size) in sorted(stored.items()):
            if sha not in wanted and sha not in unfinished:
                faults.append(
                    Fault(
                        "object-orphan",
                        path,
                        f"object {path.parent.name}{path.name[:14]}… belongs to no log or run",
                    )
                )
    if deep:
        faults += _check_readable(store, logs, stored)
    return faults


def _check_readable(
    store: Store, logs: list[dict[str, Any]], stored: dict[str, tuple[StorePath, int]]
) -> list[Fault]:
    faults = []
    for row in logs:
        sha = row["object_sha256"]
        if sha not in stored or stored[sha][1] != row["object_bytes"]:
            continue  # reported already
        path = store.objects.path_of(sha)
        if store.remote and store.objects.cached(sha) is None:
            continue  # its bytes did not hash to its name: reported already
        try:
            with store.open_log(row) as log:
                log.read_all()
        except StoreDamageError as exc:
            faults.append(
                Fault(exc.code, exc.path, f"log {row['log_id']} ({row['name']}): {exc.problem}")
            )
        except (TerrainlogError, OSError) as exc:
            faults.append(
                Fault("object-corrupt", path, f"log {row['log_id']} ({row['name']}): {exc}")
            )
    return faults


def _check_segments(segments: list[dict[str, Any]], logs: list[dict[str, Any]]) -> list[Fault]:
    faults = []
    counts = {r["log_id"]: r["sample_count"] for r in logs}
    ids = [s["segment_id"] for s in segments]
    if len(set(ids)) != len(ids):
        faults.append(
            Fault(
                "segment-duplicate",
                "tables/segments",
                f"segments: {len(ids) - len(set(ids))} duplicate segment ids",
            )
        )
    for seg in segments:
        n = counts.get(seg["log_id"])
        if n is None:
            faults.append(
                Fault(
                    "segment-orphan",
                    "tables/segments",
                    f"segment {seg['segment_id']} points at no log ({seg['log_id']})",
                )
            )
        elif not 0 <= seg["start_index"] < seg["end_index"] <= n:
            faults.append(
                Fault(
                    "segment-outside",
                    "tables/segments",
                    f"segment {seg['segment_id']} [{seg['start_index']}, "
                    f"{seg['end_index']}) lies outside its log of {n} samples",
                )
            )
    return faults


def _check_labels(events: list[dict[str, Any]], segments: list[dict[str, Any]]) -> list[Fault]:
    faults = []
    known = {s["segment_id"] for s in segments}
    ids = [e["event_id"] for e in events]
    if len(set(ids)) != len(ids):
        faults.append(
            Fault(
                "label-duplicate",
                "tables/labels",
                f"labels: {len(ids) - len(set(ids))} duplicate event ids",
            )
        )
    orphans = [e for e in events if e["segment_id"] not in known]
    if orphans:
        faults.append(
            Fault(
                "label-orphan",
                "tables/labels",
                f"labels: {len(orphans)} events point at no segment (first: event "
                f"{orphans[0]['event_id']} for segment {orphans[0]['segment_id']})",
            )
        )
    return faults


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
    for path in store.table_paths():
        name = path.name
        uri, options = delta_location(path)
        if not DeltaTable.is_deltatable(uri, storage_options=options):
            continue
        for entry in _table_history(path):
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


def _table_history(path: StorePath) -> list[dict[str, Any]]:
    from deltalake.exceptions import DeltaError

    uri, options = delta_location(path)
    try:
        return list(DeltaTable(uri, storage_options=options).history())
    except DeltaError as exc:
        first = str(exc).strip().splitlines()[0]
        raise StoreDamageError(
            "table-unreadable", path, f"its history does not read: {first}"
        ) from exc
