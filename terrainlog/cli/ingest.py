"""`terrainlog ingest`: robot logs into the store."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from terrainlog.cli.common import Subcommands, add_command, print_json, print_rows
from terrainlog.cli.progress import Progress, add_progress_arg
from terrainlog.engine.cli import add_engine_args, engine_from_args
from terrainlog.errors import SourceError

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    parser = add_command(commands, _ingest, store=True, json="print the summary as JSON")
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="log files or folders")
    parser.add_argument(
        "--profile",
        required=True,
        help="builtin profile name (see `terrainlog profile list`) or YAML file",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="processes reading logs with the local engine (default: chosen from the logs' "
        "size and the cores; in-process for one log or on two cores)",
    )
    add_engine_args(parser, "logs are read (one task per log)")
    parser.add_argument(
        "--viewer-topics",
        action="store_true",
        help="also write per-sample sensor_msgs/Imu messages for viewers (Foxglove)",
    )
    parser.add_argument(
        "--strict-labels",
        action="store_true",
        help="fail a log whose source labels (its terrain, per-row labels) are not in the "
        "store's taxonomy, instead of adding them to it with a warning",
    )
    add_progress_arg(parser)


def _ingest(args: argparse.Namespace) -> int:
    """ingest robot logs into the store

    Read robot logs (CSV, ROS 1 bags, rosbag2 folders in sqlite3 or mcap storage, MCAP
    files), map them through a robot profile onto canonical channels, resample them to one
    clock and write one normalised MCAP file per log into the store. Folders are searched for
    logs. Logs already in the store are left as they are. Source labels outside the store's
    taxonomy are added to it (a warning says so) unless --strict-labels. Exits 1 if any log
    failed; the others are still ingested. With --engine ray every log is a Ray task (on the
    cluster at --address, else a local Ray instance) and this process commits.
    """
    from terrainlog.ingest.startup import (
        fewer_collections,
        no_collection_at_exit,
        settle_without_pandas,
    )

    if args.engine == "local":  # this process runs nothing but the ingest: no pandas in it
        settle_without_pandas()
    no_collection_at_exit()
    with fewer_collections():
        return _ingest_logs(args)


def _ingest_logs(args: argparse.Namespace) -> int:
    from terrainlog.ingest import LogOutcome, discover, ingest, unmatched_files
    from terrainlog.ingest.run import START_METHOD, choose_jobs
    from terrainlog.profiles import load_profile
    from terrainlog.store import Store

    profile = load_profile(args.profile)
    found = []
    failed: list[LogOutcome] = []
    for path in args.paths:
        try:
            found.extend(discover([path], profile))
            for skipped in unmatched_files([path], profile):
                print(
                    f"warning: {skipped}: file name matches none of the profile's patterns; "
                    "skipped",
                    file=sys.stderr,
                )
        except SourceError as exc:
            failed.append(
                LogOutcome(name=path.name, path=str(path), status="failed", error=str(exc))
            )
    if not found and not Store.exists(args.store):
        _report(args, failed)  # nothing to ingest: no store is created
        return 1
    # A store this run creates stays even if no log lands: removing it could delete a store
    # that another ingest, started at the same moment, is writing into.
    engine = engine_from_args(args, jobs=choose_jobs(found, args.jobs), start_method=START_METHOD)
    store = Store.open(args.store, create=True)
    bar = Progress(args, "log").start(len(found))
    try:
        outcomes = failed + ingest(
            store,
            found,
            profile,
            engine=engine,
            viewer_topics=args.viewer_topics,
            strict_labels=args.strict_labels,
            on_done=lambda _o: bar.update(1),
        )
    finally:
        bar.close()
        engine.close()
    return _report(args, outcomes)


def _report(args: argparse.Namespace, outcomes: list[Any]) -> int:
    if args.json:
        print_json([o.as_json() for o in outcomes], indent=1)
    else:
        _print_summary(outcomes)
    return 1 if any(o.status == "failed" for o in outcomes) else 0


def _print_summary(outcomes: list[Any]) -> None:
    rows = [("log", "status", "channels", "samples", "duration_s", "warnings")]
    rows += [
        (
            o.name,
            o.status,
            ",".join(o.channels),
            str(o.samples) if o.samples else "",
            f"{o.duration_s:.1f}" if o.duration_s else "",
            str(len(o.warnings)),
        )
        for o in outcomes
    ]
    print_rows(rows)
    for o in outcomes:
        for w in o.warnings:
            print(f"warning: {o.name}: {w}", file=sys.stderr)
        if o.error:
            print(f"FAILED {o.name}: {o.error}", file=sys.stderr)
    counts = {s: sum(o.status == s for o in outcomes) for s in ("ingested", "unchanged", "failed")}
    print(
        f"{counts['ingested']} ingested, {counts['unchanged']} unchanged, {counts['failed']} failed"
    )
