"""`terrainlog dataset ...`: create, list, show, diff and tag dataset versions.

Only argparse is imported at module level; the work is imported when a command runs, so the
`terrainlog` command starts as fast with this group as without it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    add_group,
    open_store,
    plural,
    print_json,
    print_rows,
)
from terrainlog.cli.progress import Progress, add_progress_arg
from terrainlog.segment.spec import KINDS

__all__ = ["register", "version_json"]

CREATE_EPILOG = """filters (--filter, repeatable; all must hold):
  FIELD OP VALUE with OP one of == != < <= > >= in, not in, has
  purity>=0.9   robot==husky-a200   'terrain in {asphalt, snow}'   'name not in {MIXED/00}'
  duration>2    distance>=0.25      samples==256    'label!='  (an empty value means missing)
  'channels has imu'   attr.softness<0.5   param.length_m==0.3   rate==100
  meta.user==alice     'meta.user in {alice, bob}'   'meta.user!='  (logs that have a user)
  fields: label origin author confidence source_label purity member log name robot profile
          terrain duration distance samples rate channels attr.NAME param.NAME meta.NAME
  (meta.NAME: a named group of the profile's file patterns, such as user or manoeuvre)

Segments of the kind are filtered, then those without a current label under --labels
(latest: human and source events; human: human only; any: model guesses too) are left out
and counted. --split run keeps every run (log) in one fold; --split COLUMN groups by a field
instead: --split meta.user --folds <number of users> leaves one user out per fold (a log
without the field is an error naming it); without --folds, fewer than 5 groups get one fold
per group, and create says so. Folds are stratified by label as far as the groups
allow; every class in fewer groups than folds is named in a warning recorded with the
version. The version records the logs' clock rate (rate_hz), or warns when they differ.
Without --channels, X holds every channel the chosen logs share except source_label and
travel. Segments of varying length (patches, contacts) need --length N: each is resampled
linearly to N samples; with --targets step, --resample pad keeps every segment's own samples
instead, padding the shorter ones with NaN (steps without a label) to the longest, or to
--length N (a longer segment is an error naming it).
"""


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "dataset",
        """versioned training datasets of labelled segments

        Record, list, show, compare and tag dataset versions: a choice of labelled segments
        with their split into folds, fixed to the table versions it was made from.""",
    )
    _create_parser(actions)
    add_command(actions, _list, store=True, json="one JSON object per version")
    show = add_command(actions, _show, store=True, json="print the version as JSON")
    show.add_argument("ref", metavar="NAME@N")
    show.add_argument("--verify", action="store_true", help="rebuild the index, check its hash")
    diff = add_command(actions, _diff, store=True, json="print the comparison as JSON")
    diff.add_argument("old", metavar="NAME@A")
    diff.add_argument("new", metavar="NAME@B")
    diff.add_argument("--examples", type=int, default=5, help="examples of each change")
    tag = add_command(actions, _tag, store=True, json="print the tag's move as JSON")
    tag.add_argument("ref", metavar="NAME@N")
    tag.add_argument("tag", metavar="TAG")


def _create_parser(actions: Subcommands) -> None:
    create = add_command(
        actions, _create, epilog=CREATE_EPILOG, store=True, json="print the version as JSON"
    )
    create.add_argument("name", metavar="NAME")
    create.add_argument(
        "--segments",
        required=True,
        metavar="KIND",
        help=" | ".join(KINDS) + " | spans (windows of --length N samples cut from the spans of "
        "`terrainlog labels span`)",
    )
    create.add_argument("--filter", action="append", default=[], metavar="EXPR")
    create.add_argument("--labels", default="latest", metavar="RULE", help="latest|human|any")
    create.add_argument(
        "--split",
        default="run",
        metavar="COLUMN",
        help="run (default), a field such as meta.user, or segment (window-wise: a run on both "
        "sides; only to compare with papers that split so)",
    )
    create.add_argument(
        "--folds",
        type=int,
        help="folds (default 5, or one per group when there are fewer; 1: no split)",
    )
    create.add_argument("--seed", type=int, default=0, help="fold assignment seed (default 0)")
    create.add_argument("--channels", help="comma-separated CHANNEL or CHANNEL/FIELD entries")
    create.add_argument(
        "--length", type=int, help="samples per segment (resampled linearly, or padded to)"
    )
    create.add_argument(
        "--resample",
        default="linear",
        choices=("linear", "pad"),
        help="segments of another length: linear (default: each resampled to --length) or "
        "pad (--targets step: each keeps its own samples, the shorter ones end in a NaN tail "
        "to the longest or to --length, which none may exceed; steps there have no label)",
    )
    create.add_argument("--dtype", default="float32", help="float32 (default) or float64")
    create.add_argument(
        "--targets",
        default="segment",
        metavar="TARGETS",
        help="segment (default: one label per segment) or step (a label per time step, from "
        "the source's per-row labels where it has them; for the per-step pipelines)",
    )
    add_progress_arg(create)


def _create(args: argparse.Namespace) -> int:
    """record a new dataset version

    Choose labelled segments of one kind, split them into folds by run (or another group)
    and record the result as the next version of dataset NAME.
    """
    from terrainlog.datasets.create import create_dataset
    from terrainlog.datasets.folds import DEFAULT_FOLDS
    from terrainlog.datasets.model import DatasetSpec

    spec = DatasetSpec(
        kind=args.segments,
        filters=tuple(args.filter),
        label_rule=args.labels,
        split_by=args.split,
        folds=DEFAULT_FOLDS if args.folds is None else args.folds,
        seed=args.seed,
        channels=tuple(c.strip() for c in args.channels.split(",")) if args.channels else (),
        length=args.length,
        dtype=args.dtype,
        targets=args.targets,
    )
    store = open_store(args)
    with Progress(args, "phase") as bar:
        outcome = create_dataset(
            store,
            args.name,
            spec,
            resample=args.resample,
            fit_folds=args.folds is None,
            on_step=bar.step,
        )
    version = outcome.version
    if args.json:
        shown = {"created": outcome.created, "notes": list(outcome.notes), **version_json(version)}
        print_json(shown)
        return 0
    counts = version.counts
    state = "created" if outcome.created else "unchanged: the newest version is already"
    print(
        f"{state} {version.ref}: {counts['segments']} {version.spec.kind} segments, "
        f"{plural(len(counts['classes']), 'label')}, {plural(counts['groups'], 'group')} in "
        f"{plural(version.spec.folds, 'fold')} ({counts['candidates']} candidates, "
        f"{counts['filtered_out']} filtered out, "
        f"{counts['unlabelled']} unlabelled left out)"
    )
    print(f"index sha256 {version.index_sha256}")
    rate = "differs between the logs" if version.rate_hz is None else f"{version.rate_hz:g} Hz"
    print(f"rate {rate}")
    for note in outcome.notes:
        print(f"note: {note}")
    for warning in version.warnings:
        print(f"warning: {version.ref}: {warning}", file=sys.stderr)
    return 0


def version_json(version: Any) -> dict[str, Any]:
    row: dict[str, Any] = version.as_row()
    row["created_at"] = version.created_at.isoformat()
    return row


def _list(args: argparse.Namespace) -> int:
    """list datasets

    Every dataset version with its tags.
    """
    from terrainlog.datasets.catalog import Catalog

    catalog = Catalog(open_store(args))
    tags = catalog.tags()
    versions = catalog.all_versions()
    if args.json:
        for v in versions:
            named = sorted(t for t, n in tags.get(v.name, {}).items() if n == v.version)
            print_json({**version_json(v), "tags": named})
        return 0
    head = ("dataset", "kind", "segments", "labels", "groups", "folds", "created", "tags")
    rows = [head]
    for v in versions:
        named = sorted(t for t, n in tags.get(v.name, {}).items() if n == v.version)
        rows.append(
            (
                v.ref,
                v.spec.kind,
                str(v.counts["segments"]),
                str(len(v.counts["classes"])),
                str(v.counts["groups"]),
                str(v.spec.folds),
                v.created_at.strftime("%Y-%m-%d %H:%M:%S"),
                ",".join(named) or "-",
            )
        )
    print_rows(rows, right=True)
    names = {v.name for v in versions}
    print(f"{len(names)} datasets, {len(versions)} versions")
    return 0


def _show(args: argparse.Namespace) -> int:
    """describe one dataset version

    Counts per label and fold, the groups in each fold, table versions, filters, rule and
    hash of one version (NAME@N, NAME@TAG or NAME for the newest).
    """
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.datasets.describe import describe
    from terrainlog.datasets.load import load_index

    store = open_store(args)
    catalog = Catalog(store)
    version = catalog.resolve(args.ref)
    if args.verify:
        load_index(store, version.ref)
    tags = sorted(
        t for t, n in catalog.tags().get(version.name, {}).items() if n == version.version
    )
    if args.json:
        print_json({**version_json(version), "tags": tags})
        return 0
    for line in describe(version, tags):
        print(line)
    if args.verify:
        print("verified: the index rebuilt at the recorded table versions has the recorded hash")
    return 0


def _diff(args: argparse.Namespace) -> int:
    """compare two dataset versions

    Segments added and removed and labels changed from the first version to the second, with
    counts and examples.
    """
    from terrainlog.datasets.diff import diff_datasets

    result = diff_datasets(open_store(args), args.old, args.new, examples=args.examples)
    if args.json:
        print_json(result.as_json())
        return 0
    print(f"{result.old.ref} -> {result.new.ref}")
    for key, (old, new) in result.spec_changes.items():
        print(f"  {key}: {old} -> {new}")
    print(
        f"  {result.added} added, {result.removed} removed, {result.relabelled} relabelled, "
        f"{result.refolded} in another fold, {result.unchanged} unchanged"
    )
    _print_counts("added", result.added_by_label)
    _print_counts("removed", result.removed_by_label)
    _print_counts("relabelled", result.label_changes)
    for kind, rows in result.examples.items():
        for row in rows:
            print(f"  e.g. {kind}: " + " ".join(f"{k}={v}" for k, v in row.items()))
    return 0


def _print_counts(what: str, counts: dict[str, int]) -> None:
    if counts:
        print(f"  {what}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))


def _tag(args: argparse.Namespace) -> int:
    """name a dataset version

    Point TAG at version NAME@N (moving it if it named another); NAME@TAG then refers to
    that version.
    """
    from terrainlog.datasets.catalog import Catalog

    move = Catalog(open_store(args)).tag(args.ref, args.tag)
    if args.json:
        print_json(vars(move))
        return 0
    if move.previous == move.version:
        print(f"{move.name}@{move.tag} already is {move.name}@{move.version}")
    elif move.previous is None:
        print(f"tagged {move.name}@{move.version} as {move.tag}")
    else:
        print(f"moved {move.name}@{move.tag} from version {move.previous} to {move.version}")
    return 0
