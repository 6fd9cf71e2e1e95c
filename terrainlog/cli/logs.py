"""`terrainlog logs` and `terrainlog show`: what the store holds."""

from __future__ import annotations

import argparse
from typing import Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    find_log,
    open_store,
    plural,
    print_json,
    print_json_lines,
    print_rows,
)

__all__ = ["register"]

LOG_COLUMNS = (
    "log_id",
    "name",
    "robot",
    "profile",
    "terrain",
    "duration_s",
    "rate_hz",
    "sample_count",
    "channels",
    "source_kind",
)


def register(commands: Subcommands) -> None:
    add_command(commands, _logs, store=True, json="one JSON object per log")
    show = add_command(commands, _show, store=True, json="print the log as one JSON document")
    show.add_argument("log_id", metavar="LOG", help="log id (a unique prefix is enough) or name")


def _logs(args: argparse.Namespace) -> int:
    """list the logs in the store

    The logs the store holds, from its logs table, with the metadata their file names gave.
    """
    table = open_store(args).logs_table().sort_by("name")
    columns = [c for c in (*LOG_COLUMNS, "meta") if c in table.column_names]
    rows = table.select(columns).to_pylist()
    for row in rows:
        row["meta"] = dict(row.get("meta") or [])
    if args.json:
        print_json_lines(rows)
        return 0
    head = ("log_id", "name", "robot", "terrain", "duration_s", "rate_hz", "channels", "meta")
    lines = [head] + [
        (
            r["log_id"],
            r["name"],
            r["robot"],
            r["terrain"] or "-",
            f"{r['duration_s']:.1f}",
            f"{r['rate_hz']:g}",
            ",".join(r["channels"]),
            ",".join(f"{k}={v}" for k, v in sorted(r["meta"].items())) or "-",
        )
        for r in rows
    ]
    print_rows(lines)
    print(plural(len(rows), "log"))
    return 0


def _show(args: argparse.Namespace) -> int:
    """describe one normalised log

    Print the metadata, channels and gaps of one log.
    """

    store = open_store(args)
    row = find_log(store, args.log_id)
    with store.open_log(row) as log:
        if args.json:
            print_json(_log_json(row, log))
            return 0
        print(f"log {row['log_id']}  {row['name']}  ({row['source_kind']}: {row['source_path']})")
        print(
            f"clock: {log.sample_count} samples at {log.rate_hz:g} Hz from {log.clock_start_ns} ns"
        )
        for key, value in sorted(dict(row.get("meta") or []).items()):
            print(f"meta.{key}: {value}")
        info = log.resample_info()
        for name, ch in log.channels.items():
            gaps = info.get("gaps_ns", {}).get(name, [])
            print(
                f"  {name}: {ch.method}, {len(gaps)} gaps, "
                f"{info.get('valid_samples', {}).get(name, 0)} valid samples"
            )
            for f, u in zip(ch.fields, ch.units, strict=True):
                print(f"    {f} [{u}]")
        for w in row["warnings"] or []:
            print(f"  warning: {w}")
    return 0


def _log_json(row: dict[str, Any], log: Any) -> dict[str, Any]:
    """`show --json`: what `show` prints, as one document."""
    info = log.resample_info()
    channels = {
        name: {
            "method": ch.method,
            "gaps_ns": info.get("gaps_ns", {}).get(name, []),
            "valid_samples": info.get("valid_samples", {}).get(name, 0),
            "fields": [{"name": f, "unit": u} for f, u in zip(ch.fields, ch.units, strict=True)],
        }
        for name, ch in log.channels.items()
    }
    return {
        "log_id": row["log_id"],
        "name": row["name"],
        "source_kind": row["source_kind"],
        "source_path": row["source_path"],
        "sample_count": log.sample_count,
        "rate_hz": log.rate_hz,
        "clock_start_ns": log.clock_start_ns,
        "meta": dict(row.get("meta") or []),
        "channels": channels,
        "warnings": list(row["warnings"] or []),
    }
