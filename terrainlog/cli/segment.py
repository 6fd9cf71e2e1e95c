"""`terrainlog segment` and `terrainlog segments`: cut stored logs, list their segments."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    find_log,
    key_values,
    log_ids_arg,
    open_store,
    param_arg,
    plural,
    print_json,
    print_json_lines,
    segment_text,
)
from terrainlog.cli.progress import Progress, add_progress_arg
from terrainlog.segment.spec import KINDS

__all__ = ["kinds_help", "register"]

_HEAD = segment_text({"segment_id": "segment", "log_id": "log", "kind": "kind", "member": "member"})


def kinds_help() -> str:
    """The kinds and their parameters with defaults, from the spec dataclasses themselves."""
    lines = ["kinds and their parameters (--param KEY=VALUE), with defaults:"]
    for name, spec in KINDS.items():
        lines.append(f"  {name:8} {(spec.__doc__ or '').strip().splitlines()[0]}")
        params = [
            f"{f.name}={_default_text(f)}" for f in dataclasses.fields(spec) if f.name != "kind"
        ]
        lines.append("           " + " ".join(params))
    return "\n".join(lines) + "\n"


def _default_text(field: dataclasses.Field[Any]) -> str:
    value = field.default
    if isinstance(value, tuple):
        return "[" + ",".join(map(str, value)) + "]"
    return str(value)


def register(commands: Subcommands) -> None:
    seg = add_command(
        commands, _segment, epilog=kinds_help(), store=True, json="print the outcome as JSON"
    )
    seg.add_argument("--kind", required=True, choices=list(KINDS))
    param_arg(seg, "a parameter of the kind (repeatable), e.g. length_m=0.5")
    seg.add_argument(
        "--log",
        action="append",
        default=[],
        metavar="LOG",
        help="only these logs (a name or an id prefix; repeatable)",
    )
    add_progress_arg(seg)
    segs = add_command(commands, _segments, store=True, json="one JSON object per segment")
    segs.add_argument("--kind", choices=list(KINDS))
    segs.add_argument("--log", help="only this log (id prefix or name)")


def _segment(args: argparse.Namespace) -> int:
    """add a segmentation to logs in the store

    Cut logs already in the store into segments of another kind or with other parameters,
    and append them to the segments table. The normalised files are not rewritten. Segment
    ids are stable: running the same segmentation twice adds nothing.
    """
    from terrainlog.segment import parse_spec
    from terrainlog.segment.spec import parse_params
    from terrainlog.segment.stored import segment_stored

    raw: dict[str, Any] = {"kind": args.kind}
    raw.update(parse_params(key_values(args.param)))
    spec = parse_spec(raw, "--param")
    store = open_store(args)
    with Progress(args, "log") as bar:
        outcomes = segment_stored(store, spec, log_ids_arg(store, args.log) or None, bar.step)
    if args.json:
        print_json([{k: v for k, v in vars(o).items() if k != "rows"} for o in outcomes])
    for o in outcomes:
        if o.error:
            print(f"FAILED {o.error}", file=sys.stderr)
        elif not args.json:
            print(f"{o.name}  {o.log_id}  {o.segments} segments, {o.added} new")
    return 1 if any(o.error for o in outcomes) else 0


def _segments(args: argparse.Namespace) -> int:
    """list segments in the store

    Segments from the store's segments table, by log, kind, member and start: the segment id,
    its log's id, its kind, the member (leg or foot; - for the whole robot), its first and
    end clock samples, and the label the source gives it with the share of its samples that
    carry that label.
    """
    store = open_store(args)
    log_id = None if args.log is None else find_log(store, args.log)["log_id"]
    rows = [
        r
        for r in store.segments_table().to_pylist()
        if (args.kind is None or r["kind"] == args.kind) and (log_id in (None, r["log_id"]))
    ]
    rows.sort(key=lambda r: (r["log_id"], r["kind"], r["member"], r["start_index"]))
    if args.json:
        print_json_lines(rows)
        return 0
    if rows:
        print(f"{_HEAD} {'samples':>17} source label (purity)")
    for r in rows:
        label = r["label"] or "-"
        purity = "" if r["purity"] is None else f" ({r['purity']:.2f})"
        print(f"{segment_text(r)} {r['start_index']:>8}-{r['end_index']:<8} {label}{purity}")
    print(plural(len(rows), "segment"))
    return 0
