"""`terrainlog store verify --since-last`: check only what was added since the last check.

A whole check (`verify`) that finds no fault records, in `cache/verify/state.json`, how far
each table was verified (its version and the sha256 of that version's commit file) and the
objects it checked. The next `--since-last` run checks the cheap whole-store parts as the
full check does (store marker, outside paths, journal, head marks and seals, taxonomy,
claims, writer leftovers) and, of the tables and objects, only the commits after the
recorded version, the data files they add (read as parquet, row counts), the rows in those
files (new objects present, sized and hashed, new segments inside a log, new label events
on a known segment, no id twice among the new rows) and objects no row names.

The record is derived data and is not believed without checks: its form, its own digest,
and for every table that its version's commit file is still there with the recorded
sha256 and is not after the table's head mark or seal. Where any check fails (or there is
no record, or the store is on S3), the run is a whole check and says why. Damage to parts
verified before (an old commit, an old data file, an old object) is not found again by
this mode; the full check (`store verify`) finds it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from terrainlog.store import verify as full
from terrainlog.store.damage import (
    SHA256,
    Fault,
    StoreDamageError,
    TableScan,
    _check_parquet,
    _head_faults,
    _read_commit,
    commit_file,
    probe_newest,
    read_head,
    scan_table,
)
from terrainlog.store.expiry import read_expired
from terrainlog.store.files import write_atomic
from terrainlog.store.journal import QUARANTINE
from terrainlog.store.objects import hash_file
from terrainlog.store.store import Store

__all__ = ["STATE", "Checked", "record_state", "verify_and_record", "verify_since_last"]

STATE = "cache/verify/state.json"
FORMAT = 1
MAX_STATE = 64 << 20


@dataclass
class Checked:
    """What a `--since-last` run did: its faults, `incremental` or `full` (with why), and
    what it read (data files read as parquet, objects hashed)."""

    faults: list[Fault]
    mode: str
    note: str
    files_read: list[str] = field(default_factory=list)
    objects_hashed: list[str] = field(default_factory=list)


def _digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _table_state(store: Store) -> dict[str, dict[str, Any]]:
    tables: dict[str, dict[str, Any]] = {}
    for path in store.table_paths():
        head = read_head(path)
        if head is None:
            continue
        version = probe_newest(path, head) if commit_file(path, head).is_file() else None
        if version is None:
            continue
        sha = hashlib.sha256(commit_file(path, version).read_bytes()).hexdigest()
        files = sorted(scan_table(path, upto=version).live)
        tables[path.name] = {"version": version, "commit_sha256": sha, "files": files}
    return tables


def record_state(store: Store, objects: set[str], tables: dict[str, dict[str, Any]]) -> None:
    """Write the record of a check that found no fault (folder stores only)."""
    if store.remote:
        return
    body = {"format": FORMAT, "tables": tables, "objects": sorted(objects)}
    path = store.root / STATE
    try:
        Path(str(path)).parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps({**body, "digest": _digest(body)}).encode())
    except OSError:
        pass  # a store this user may only read: the next --since-last is a whole check


def verify_and_record(
    store: Store, *, deep: bool = True, on_step: Callable[[int, int], None] | None = None
) -> list[Fault]:
    """The whole check (`verify`); where it is deep and finds no fault, the record of it
    (the tables' versions and the objects taken before the check: never past what it read)."""
    record = deep and not store.remote
    try:
        tables = _table_state(store) if record else {}
        objects = store.referenced_objects() if record else set()
    except (StoreDamageError, OSError):
        record = False  # the check names the damage; nothing is recorded
    faults = full.verify(store, deep=deep, on_step=on_step)
    if not faults and record:
        record_state(store, objects, tables)
    return faults


def _load_state(store: Store) -> tuple[dict[str, Any] | None, str]:
    """The record when it is well formed and bound to the tables as they are; else None and
    why it is not believed."""
    if store.remote:
        return None, "an S3 store keeps no verified-state record"
    path = Path(str(store.root / STATE))
    if not path.is_file() or path.is_symlink():
        return None, f"no verified-state record ({STATE})"
    try:
        if path.stat().st_size > MAX_STATE:
            raise ValueError("too large")
        raw = json.loads(path.read_bytes())
        body = {k: raw[k] for k in ("format", "tables", "objects")}
        if raw.get("digest") != _digest(body) or body["format"] != FORMAT:
            raise ValueError("its digest or format is not the one the store writes")
        if not isinstance(body["objects"], list) or not all(
            isinstance(s, str) and SHA256.fullmatch(s) for s in body["objects"]
        ):
            raise ValueError("its objects are not sha256 names")
        tables = body["tables"]
        if not isinstance(tables, dict):
            raise ValueError("its tables are not a mapping")
        known = {p.name: p for p in store.table_paths()}
        for name, entry in tables.items():
            version, sha = entry["version"], entry["commit_sha256"]
            if name not in known or not isinstance(version, int) or version < 0:
                raise ValueError(f"table {name!r} or its version is not the store's")
            commit = commit_file(known[name], version)
            expired = read_expired(known[name])
            if expired is not None and version < expired.before and not commit.is_file():
                # Its commit expired (store/expiry.py): the record's own digest and the
                # files it names vouch for it; what came since is checked from the files.
                if not isinstance(entry.get("files"), list):
                    raise ValueError(f"version {version} of {name} expired")
            elif not commit.is_file():
                raise ValueError(f"version {version} of {name} is gone")
            elif hashlib.sha256(commit.read_bytes()).hexdigest() != sha:
                raise ValueError(f"version {version} of {name} is not the commit verified")
            head = read_head(known[name])
            if head is not None and version > head:
                raise ValueError(f"{name}: verified past its head mark")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return None, f"the verified-state record is not believed ({exc})"
    return body, "state"


def verify_since_last(
    store: Store, *, deep: bool = True, on_step: Callable[[int, int], None] | None = None
) -> Checked:
    """Check what was added since the last recorded check, or the whole store where the
    record is missing or not believed; a run without faults records the new state."""
    state, why = _load_state(store)
    if state is None:
        faults = verify_and_record(store, deep=deep, on_step=on_step)
        return Checked(faults, "full", f"{why}: the whole store was checked")
    checked = Checked([], "incremental", "")
    step = on_step or (lambda _done, _total: None)
    faults = checked.faults
    faults += full._check_marker(store)
    faults += store.outside_faults()
    faults += full._check_journals(store)
    new_rows: dict[str, list[dict[str, Any]]] = {}
    tables_now: dict[str, dict[str, Any]] = {}
    paths = store.table_paths()
    for number, table in enumerate(paths, 1):
        entry = state["tables"].get(table.name)
        rows, now = _check_table(table, entry, deep, checked)
        new_rows[table.name] = rows
        if now is not None:
            tables_now[table.name] = now
        step(number, len(paths) + 2)
    objects = set(state["objects"])
    objects |= _check_new_objects(store, new_rows, deep, checked)
    objects |= full._unfinished(store)[1]  # an unfinished transaction's: not orphans
    stored = full._stored_objects(store)
    faults += [
        Fault(
            "object-orphan",
            path,
            f"object {path.parent.name}{path.name[:14]}… belongs to no log or run",
        )
        for sha, (path, _size) in sorted(stored.items())
        if sha not in objects
    ]
    try:
        faults += _check_new_rows(store, new_rows)
    except StoreDamageError as exc:
        faults.append(Fault(exc.code, exc.path, exc.problem))
    step(len(paths) + 1, len(paths) + 2)
    faults += full._check_taxonomy(store)
    faults += full._check_claims(store)
    for folder in ("tmp", "journal"):
        where = store.root / folder
        left = sorted(p.name for p in where.iterdir()) if where.is_dir() else []
        left = [n for n in left if not (folder == "journal" and n == QUARANTINE)]
        if left:
            faults.append(
                Fault(
                    "writer-leftover",
                    where,
                    f"{folder}/: left behind by a writer: {', '.join(left)}",
                )
            )
    step(len(paths) + 2, len(paths) + 2)
    added = sum(len(r) for r in new_rows.values())
    checked.note = (
        f"checked since the last verify: {added} new rows, {len(checked.files_read)} new "
        f"data files, {len(checked.objects_hashed)} new objects (older parts are not "
        "re-checked: run without --since-last for that)"
    )
    if not faults and deep:
        record_state(store, objects & set(stored), tables_now)
    return checked


def _check_table(
    table: Any, entry: dict[str, Any] | None, deep: bool, checked: Checked
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Faults of the commits after the verified version and of the data files they add
    (into `checked`); the rows of those files and the table's new verified point."""
    import pyarrow.parquet as pq

    faults = checked.faults
    log = table / "_delta_log"
    sizes: dict[str, tuple[int | None, int | None]]
    head_faults, sealed = _head_faults(table, log)
    faults += head_faults
    if entry is None:  # a table the record does not know: all of it is new
        scan = scan_table(table, deep=deep)
        faults += scan.faults
        start, adds = -1, sorted(scan.live)
        newest = scan.newest
        sizes = {n: (scan.live[n], scan.records.get(n)) for n in adds}
    else:
        start = entry["version"]
        expired = read_expired(table)
        if expired is not None and start < expired.before:
            start = expired.before  # the commits between expired; the files tell the rest
        newest = probe_newest(table, start)
        head = max((v for v in (read_head(table), sealed) if v is not None), default=None)
        if head is not None and newest < head:
            faults.append(
                Fault(
                    "table-commit-missing",
                    commit_file(table, newest + 1),
                    f"the log ends at version {newest}, yet version {head} was committed",
                )
            )
        sizes = {}
        for version in range(start + 1, newest + 1):
            commit = _read_commit(commit_file(table, version))
            if commit.problem is not None:
                faults.append(
                    Fault("table-commit-corrupt", commit_file(table, version), commit.problem)
                )
                continue
            for path in commit.removes:
                sizes.pop(path, None)
            for path, size, records in commit.adds:
                sizes[path] = (size, records)
        if isinstance(entry.get("files"), list):
            # The live files now that were not live at the verified version: what the
            # commits since added (and a compaction rewrote), however many expired since.
            now_scan = scan_table(table, upto=newest)
            faults += [f for f in now_scan.faults if f not in faults]
            known_files = set(entry["files"])
            sizes = {
                n: (now_scan.live[n], now_scan.records.get(n))
                for n in now_scan.live
                if n not in known_files
            }
        adds = sorted(sizes)
    rows: list[dict[str, Any]] = []
    for name in adds:
        path = table / name
        size, records = sizes.get(name) or (None, None)
        if not path.is_file():
            faults.append(Fault("table-file-missing", path, "a data file the table names is gone"))
            continue
        if size is not None and path.stat().st_size != size:
            faults.append(
                Fault(
                    "table-file-corrupt",
                    path,
                    f"{path.stat().st_size} bytes, its commit says {size}",
                )
            )
            continue
        probe = TableScan()
        if deep:
            _check_parquet(path, records, probe)
        if probe.faults:
            faults += probe.faults
            continue
        checked.files_read.append(str(path))
        try:
            rows += pq.ParquetFile(path).read().to_pylist()
        except Exception as exc:  # any failure to read it is the fault (as in damage.py)
            faults.append(Fault("table-file-corrupt", path, f"does not read as parquet: {exc}"))
    now = None
    if newest is not None and newest >= 0 and commit_file(table, newest).is_file():
        sha = hashlib.sha256(commit_file(table, newest).read_bytes()).hexdigest()
        files = sorted(scan_table(table, upto=newest).live)
        now = {"version": newest, "commit_sha256": sha, "files": files}
    return rows, now


def _check_new_objects(
    store: Store, new_rows: dict[str, list[dict[str, Any]]], deep: bool, checked: Checked
) -> set[str]:
    """The objects the new log and run rows name, each checked (present, size, sha256 and,
    for logs, readable); returns their names."""
    wanted: dict[str, tuple[str, int | None]] = {}
    logs = new_rows.get("logs", [])
    for row in logs:
        wanted[row["object_sha256"]] = (f"log {row['log_id']} ({row['name']})", row["object_bytes"])
        for f in row["source_files"] or []:
            wanted.setdefault(
                f["sha256"], (f"source {f['path']} of log {row['log_id']}", f["bytes"])
            )
    for run in new_rows.get("runs", []):
        wanted[run["model_sha256"]] = (f"the model of run {run['run_id']}", None)
        wanted[run["predictions_sha256"]] = (f"the predictions of run {run['run_id']}", None)
    for sha, (owner, size) in sorted(wanted.items()):
        if not SHA256.fullmatch(str(sha)):
            checked.faults.append(
                Fault("path-outside", store.objects.root, f"{owner} names {str(sha)[:80]!r}")
            )
            continue
        path = Path(str(store.objects.path_of(sha)))
        if not path.is_file():
            checked.faults.append(
                Fault("object-missing", path, f"object {sha[:16]}… of {owner} is missing")
            )
        elif size is not None and path.stat().st_size != size:
            checked.faults.append(
                Fault(
                    "object-mismatch",
                    path,
                    f"object {sha[:16]}… of {owner} has {path.stat().st_size} bytes, "
                    f"the table says {size}",
                )
            )
        elif deep:
            checked.objects_hashed.append(sha)
            if hash_file(path)[0] != sha:
                checked.faults.append(
                    Fault(
                        "object-corrupt",
                        path,
                        f"object {sha[:16]}… of {owner}: its bytes do not hash to its name",
                    )
                )
    if deep and logs:
        stored = {
            s: (Path(str(store.objects.path_of(s))), b)
            for s, (_o, b) in wanted.items()
            if b is not None
        }
        present = {s: (p, p.stat().st_size) for s, (p, _b) in stored.items() if p.is_file()}
        checked.faults.extend(full._check_readable(store, logs, present))  # type: ignore[arg-type]
    return {s for s in wanted if SHA256.fullmatch(str(s))}


def _check_new_rows(store: Store, new_rows: dict[str, list[dict[str, Any]]]) -> list[Fault]:
    """New segments inside a log of the store, new label events on a known segment, and no
    id twice among the new rows (not checked against the rows verified before)."""
    faults: list[Fault] = []
    segments = new_rows.get("segments", [])
    if segments:
        needed = {s["log_id"] for s in segments}
        logs = [
            r
            for r in store.logs.read(columns=["log_id", "sample_count"]).to_pylist()
            if r["log_id"] in needed
        ]  # one row per log: small beside the segments
        faults += full._check_segments(segments, logs)
    labels = new_rows.get("labels", [])
    if labels:
        wanted = {e["segment_id"] for e in labels if e["segment_id"]}
        found = store.segments.lookup("segment_id", wanted, ["log_id"]).to_pylist()
        owners = {r["segment_id"]: r["log_id"] for r in found}
        log_ids = store.logs.keys("log_id")  # one per log: small beside the segments
        known = {s for s, log in owners.items() if log in log_ids}
        faults += full._check_labels(labels, [{"segment_id": s} for s in known])
    return faults
