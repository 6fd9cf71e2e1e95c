"""`terrainlog store verify|log`: check the store and show how its tables grew."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from terrainlog.cli.common import Subcommands, add_command, add_group, open_store, print_json
from terrainlog.cli.progress import Progress, add_progress_arg

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "store",
        """check the store and its history

        Verify the store or show how its tables grew.""",
    )
    verify = add_command(
        actions,
        _verify,
        store=True,
        json="print the result as one JSON document: the faults (code, path, message) and "
        "the row counts",
    )
    add_progress_arg(verify)
    verify.add_argument(
        "--quick",
        action="store_true",
        help="sizes only: do not re-hash objects or read normalised files",
    )
    verify.add_argument(
        "--since-last",
        action="store_true",
        help="check only what was added since the last verify that found no fault (the "
        "record in cache/verify/state.json; a whole check where it is missing or not "
        "believed); damage to parts verified before is not found again",
    )
    add_command(actions, _history, name="log", store=True, json="one JSON object per version")
    add_command(actions, _optimize, store=True, json="one JSON object per table")


def _verify(args: argparse.Namespace) -> int:
    """check every table version, object, row, segment and label

    Read every version's commit of every table and check it against the data files; check
    that every object a table names is present with the right bytes and is the log its row
    names, every normalised file reads with its CRCs, no object is orphaned, every segment
    lies inside its log and every label event points at a segment; check the store's marker
    and journal. Each fault is printed as `FAULT <code>: <file>: <message>`, then one line
    `STORE: N faults (row counts)`; exits 1 if there is any fault. A whole check that finds
    no fault records how far it got (cache/verify/state.json); `--since-last` then checks only
    what was added since (and the whole store where that record is missing or does not match
    the tables, saying so).
    """
    from terrainlog.store import Store
    from terrainlog.store.verify import verify_root
    from terrainlog.store.verify_state import verify_and_record, verify_since_last

    if not Store.exists(args.store):
        open_store(args)  # raises: not a store
    check: dict[str, str] | None = None
    with Progress(args, "check") as bar:
        store, faults = verify_root(args.store, deep=False, on_step=None, marker_only=True)
        if store is not None and args.since_last:
            done = verify_since_last(store, deep=not args.quick, on_step=bar.step)
            faults, check = done.faults, {"mode": done.mode, "note": done.note}
        elif store is not None:
            faults = verify_and_record(store, deep=not args.quick, on_step=bar.step)
    rows = _row_counts(store) if store is not None else None
    if args.json:
        document: dict[str, Any] = {
            "store": str(args.store),
            "faults": [{"code": f.code, "path": str(f.path), "message": f.message} for f in faults],
            "rows": rows,
        }
        if check is not None:
            document["check"] = check
        print_json(document)
        return 1 if faults else 0
    if check is not None:
        print(f"{check['mode']} check: {check['note']}", file=sys.stderr)
    for fault in faults:
        print(f"FAULT {fault.line(args.store)}", file=sys.stderr)
    counts = (
        ", ".join(
            f"{n} {name}" if n is not None else f"{name} unreadable" for name, n in rows.items()
        )
        if rows is not None
        else "the store's marker does not read"
    )
    print(f"{args.store}: {len(faults)} faults ({counts})")
    return 1 if faults else 0


def _row_counts(store: Any) -> dict[str, int | None]:
    """Rows of the logs, segments and labels tables (None: the table does not read), from
    the row counts of their commits (`Table.row_count`: no data file read)."""
    from terrainlog.store import StoreDamageError

    counts: dict[str, int | None] = {}
    for name in ("logs", "segments", "labels"):
        try:
            counts[name] = getattr(store, name).row_count()  # commit statistics, no read
        except StoreDamageError:
            counts[name] = None
    return counts


def _history(args: argparse.Namespace) -> int:
    """the history of the store's tables

    Every version of every table, with what it changed.
    """
    from terrainlog.store.verify import history

    for change in history(open_store(args)):
        if args.json:
            print_json(vars(change))
            continue
        added = "" if change.rows_added is None else f" +{change.rows_added} rows"
        print(
            f"{change.time:%Y-%m-%d %H:%M:%S}  {change.table}@{change.version}  "
            f"{change.operation}{added}  {change.description}"
        )
    return 0


def _optimize(args: argparse.Namespace) -> int:
    """compact small table files, write checkpoints, remove unreferenced files

    For every table: rewrite its small data files into a few (Delta's optimize.compact), write
    a checkpoint, and remove the data files and log files no version within the retention
    ($TERRAINLOG_RETENTION_HOURS, default 0.25) needs, keeping those of every version a
    dataset or retrain record pins. Safe while other writers and the label UI run.
    """
    from terrainlog.store.maintenance import optimize_store

    store = open_store(args)
    results = optimize_store(store)
    if args.json:  # an action: one document, the tables in it
        print_json({"store": str(store.root), "tables": [d.as_dict() for d in results]})
        return 0
    for done in results:
        print(
            f"{done.table}: {done.files_before} -> {done.files_after} files "
            f"({done.files_compacted} compacted into {done.files_added}), version "
            f"{done.version_before} -> {done.version_after}, {done.files_removed} removed, "
            f"{done.seconds:.2f} s"
        )
    return 0
