"""`terrainlog export`: stored logs as files for other tools (`export foxglove`)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    add_group,
    find_log,
    open_store,
    print_json,
)
from terrainlog.cli.progress import Progress, add_progress_arg
from terrainlog.errors import TerrainlogError

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "export",
        "export a stored log for another tool\n\n"
        "Write a stored log as a file for another tool; the store is left unchanged.",
    )
    fox = add_command(
        actions,
        _foxglove,
        name="foxglove",
        store=True,
        json="print the result as one JSON document",
    )
    fox.add_argument("log", metavar="LOG", help="log id (or prefix) or name")
    fox.add_argument("-o", "--output", type=Path, required=True, help="the MCAP file to write")
    fox.add_argument(
        "--start",
        help="wall-clock time of the first sample (ISO 8601, e.g. 2023-05-04T10:00:00Z), for a "
        "log whose source had no absolute clock (or to move it)",
    )
    fox.add_argument("--channels", help="comma-separated channels (default: every channel)")
    fox.add_argument("--force", action="store_true", help="overwrite the output file")
    add_progress_arg(fox)


def _start_ns(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        when = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError as exc:
        raise TerrainlogError(
            f"--start {text!r}: expected an ISO 8601 time such as 2023-05-04T10:00:00Z"
        ) from exc
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    seconds = int(when.timestamp())
    return seconds * 1_000_000_000 + when.microsecond * 1000


def _iso(ns: int) -> str:
    when = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


def _foxglove(args: argparse.Namespace) -> int:
    """write a stored log as an MCAP file for Foxglove (per-sample topics, segments)

    Write one stored log as a new MCAP file that Foxglove shows: one message per clock
    sample on /terrainlog/<channel> for every channel (Plot, Raw Messages, State
    Transitions for source_label), DGPS as sensor_msgs/NavSatFix on /terrainlog/gnss/fix
    (Map), and each segment as rcl_interfaces/msg/Log on /terrainlog/segments (Log) and as
    terrainlog_msgs/msg/Segment on /terrainlog/segments/detail. Times are the source's
    clock; a source without an absolute clock starts at 1970-01-01 unless --start is given.
    docs/foxglove.md names the panels; docs/foxglove/terrainlog-layout.json is a layout.
    """
    from terrainlog.export.foxglove import export_foxglove

    start_ns = _start_ns(args.start)
    store = open_store(args)
    row = find_log(store, args.log)
    channels = [c for c in args.channels.split(",") if c] if args.channels else None
    with Progress(args, "samples", desc="export") as bar:
        result = export_foxglove(
            store,
            row,
            args.output,
            start_ns=start_ns,
            channels=channels,
            overwrite=args.force,
            progress=bar.step,
        )
    if args.json:
        doc = {
            "path": str(result.path),
            "log_id": result.log_id,
            "name": result.name,
            "samples": result.samples,
            "clock": result.clock,
            "start_ns": result.start_ns,
            "messages": result.messages,
            "fields": result.fields,
        }
        print_json(doc)
        return 0
    topics = len(result.messages)
    print(
        f"wrote {result.path}: log {result.name} ({result.log_id}), {result.message_count} "
        f"messages on {topics} topics, {result.samples} samples per channel"
    )
    if result.clock == "relative":
        print(
            f"note: the source of {result.name} has no absolute clock: times count from "
            f"{_iso(result.start_ns)} (the epoch) plus the elapsed time; --start sets the "
            "wall clock",
            file=sys.stderr,
        )
    else:
        print(f"clock: {result.clock}, first sample at {_iso(result.start_ns)}")
    return 0
