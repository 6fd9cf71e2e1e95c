"""`terrainlog labels`: add, clear, import, export, list and trace label events; agreement
between labellers and the disagreements a reviewer settles; spans; show or check the store's
taxonomy."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    add_group,
    author_name,
    find_log,
    format_rows,
    open_store,
    plural,
    print_json,
    print_json_lines,
    segment_text,
    store_location_arg,
)
from terrainlog.errors import TerrainlogError
from terrainlog.segment.spec import KINDS

if TYPE_CHECKING:
    import pyarrow as pa

    from terrainlog.labels.taxonomy import Taxonomy

__all__ = ["register"]

RULES = ("latest", "human", "any")

RULE_HELP = (
    "resolution rule: latest (human, review and source events; default), human (human and "
    "review events), any (model events too)"
)


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "labels",
        """label segments and exchange labels with other tools

        Label events per segment: append-only, checked against the store's segments and
        terrain taxonomy (<store>/taxonomy.yaml, the builtin default where absent). The current
        label of a segment is its latest event under a rule.""",
    )
    add = add_command(actions, _add, store=True, json="print the outcome as JSON")
    add.add_argument("label", help="terrain name (see `terrainlog labels taxonomy`)")
    add.add_argument("segment_ids", nargs="+", metavar="SEGMENT_ID")
    _author_args(add)
    add.add_argument("--confidence", type=float, help="in [0, 1]")
    add.add_argument(
        "--attr",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a terrain attribute of the taxonomy, e.g. softness=0.4 (repeatable)",
    )
    clear = add_command(actions, _clear, store=True, json="print the outcome as JSON")
    clear.add_argument("segment_ids", nargs="+", metavar="SEGMENT_ID")
    _author_args(clear)
    _exchange_parsers(actions)
    listing = add_command(
        actions,
        _list,
        store=True,
        json="one JSON object per segment (with --counts: per terrain)",
    )
    listing.add_argument("--rule", choices=RULES, default="latest", help=RULE_HELP)
    listing.add_argument("--kind", choices=list(KINDS))
    listing.add_argument("--log", help="only this log (its name or an id prefix)")
    listing.add_argument("--counts", action="store_true", help="segments per terrain and class")
    history = add_command(actions, _history, store=True, json="one JSON object per event")
    history.add_argument("segment_id")
    _review_parsers(actions)
    _span_parsers(actions)
    _taxonomy_parser(actions)


def _author_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--author", help="who labels (default: $TERRAINLOG_AUTHOR or the login name)"
    )
    parser.add_argument(
        "--origin",
        default="human",
        help="human (default), review (a reviewer settling a disagreement), source or "
        "model:<run id>",
    )
    parser.add_argument("--note", help="a note kept with the events")


def _review_parsers(actions: Subcommands) -> None:
    add_command(
        actions,
        _agreement,
        store=True,
        json="one document: authors, pairs (with kappa), disagreements, settled",
    )
    found = add_command(actions, _disagreements, store=True, json="one JSON object per segment")
    found.add_argument(
        "--settled", action="store_true", help="also those a review settled (marked so)"
    )


def _span_parsers(actions: Subcommands) -> None:
    span = add_command(actions, _span, store=True, json="print the span and its segments as JSON")
    span.add_argument("log", metavar="LOG", help="a log's name or id prefix")
    span.add_argument("start", type=float, metavar="START", help="seconds from the log's start")
    span.add_argument("end", type=float, metavar="END", help="seconds from the log's start")
    span.add_argument("label", metavar="LABEL", help="terrain name")
    span.add_argument(
        "--kind", choices=list(KINDS), default="window", help="segments it labels (default window)"
    )
    span.add_argument(
        "--min-overlap",
        type=float,
        default=0.5,
        metavar="SHARE",
        help="label a segment the span covers by at least this share of its samples (0.5)",
    )
    _author_args(span)
    undo = add_command(
        actions, _span_undo, name="span-undo", store=True, json="print the undo as JSON"
    )
    undo.add_argument("span_id", metavar="SPAN_ID")
    undo.add_argument("--author", help="who undoes (default: $TERRAINLOG_AUTHOR or the login name)")
    undo.add_argument("--note", help="a note kept with the undo")
    spans = add_command(actions, _spans, store=True, json="one JSON object per span row")
    spans.add_argument("--log", help="only this log (its name or an id prefix)")
    spans.add_argument("--all", action="store_true", help="undone spans and undo rows too")


def _exchange_parsers(actions: Subcommands) -> None:
    imp = add_command(actions, _import, store=True, json="print the outcome as JSON")
    imp.add_argument("file", type=Path, metavar="FILE", help="a .csv or .parquet file")
    imp.add_argument("--author", help="author of rows without one (default: login name)")
    imp.add_argument("--origin", default="human", help="origin of rows without one")
    imp.add_argument("--dry-run", action="store_true", help="check the file, append nothing")
    exp = add_command(actions, _export, store=True, json="print the outcome as JSON")
    exp.add_argument("--output", "-o", type=Path, required=True, metavar="FILE")
    exp.add_argument("--format", choices=["csv", "parquet"], help="default: from the suffix")
    exp.add_argument("--rule", choices=RULES, help=RULE_HELP)
    exp.add_argument("--all-events", action="store_true", help="every event, not a rule's")


def _taxonomy_parser(actions: Subcommands) -> None:
    tax = add_command(
        actions,
        _taxonomy,
        store=True,
        json="print the result of --check or --set (else the taxonomy, as `list --json`) as JSON",
    )
    which = tax.add_mutually_exclusive_group()
    which.add_argument("--check", type=Path, metavar="FILE", help="validate a taxonomy file")
    which.add_argument("--set", type=Path, metavar="FILE", help="check, then install FILE")
    edits = tax.add_subparsers(dest="taxonomy_command", metavar="[ACTION]")
    add = add_command(edits, _taxonomy_add, name="add", json="print the edit as JSON")
    add.add_argument("names", nargs="+", metavar="NAME", help="terrain names, e.g. dirt_road")
    add.add_argument("--class", dest="terrain_class", metavar="CLASS", help="the terrains' class")
    listing = add_command(edits, _taxonomy_list, name="list", json="print as JSON")
    for action in (add, listing):
        _action_store_arg(action)


def _action_store_arg(parser: argparse.ArgumentParser) -> None:
    """--store on a `labels taxonomy` action; without a default of its own, so that
    `labels taxonomy --store S list` keeps S."""
    parser.add_argument(
        "--store",
        type=store_location_arg,
        default=argparse.SUPPRESS,
        help="store folder or s3://bucket/prefix (default: $TERRAINLOG_STORE or "
        "./terrainlog-store)",
    )


def _author(args: argparse.Namespace) -> str:
    return author_name(args.author)


def _attributes(items: list[str]) -> dict[str, float]:
    attributes = {}
    for item in items:
        name, _, value = item.partition("=")
        try:
            attributes[name.strip()] = float(value)
        except ValueError:
            raise TerrainlogError(
                f"--attr {item!r}: expected NAME=NUMBER, e.g. softness=0.4"
            ) from None
    return attributes


def _append(args: argparse.Namespace, label: str | None, extra: dict[str, Any]) -> int:
    from terrainlog.labels.events import LabelEvent, append_events

    author = _author(args)
    events = [
        LabelEvent(
            segment_id=seg, label=label, author=author, origin=args.origin, note=args.note, **extra
        )
        for seg in args.segment_ids
    ]
    appended = append_events(
        open_store(args),
        events,
        names=[f"segment {seg}" for seg in args.segment_ids],
        description=f"labels {args.labels_command}",
    )
    if args.json:
        print_json(
            {
                "appended": len(appended.event_ids),
                "label": label,
                "author": author,
                "origin": args.origin,
                "event_ids": list(appended.event_ids),
            }
        )
        return 0
    print(
        f"{len(appended.event_ids)} label events appended: {label or 'cleared'} "
        f"(author {author}, origin {args.origin})"
    )
    return 0


def _add(args: argparse.Namespace) -> int:
    """label segments

    Append one label event per segment: LABEL, a terrain of the taxonomy.
    """
    extra = {"confidence": args.confidence, "attributes": _attributes(args.attr)}
    return _append(args, args.label, extra)


def _clear(args: argparse.Namespace) -> int:
    """clear the label of segments

    Append one clearing event per segment; earlier events stay in history.
    """
    return _append(args, None, {})


def _import(args: argparse.Namespace) -> int:
    """import label events from a CSV or Parquet file

    One event per row. Columns: segment_id, label (blank clears), and optionally author,
    origin, confidence, note, one column per taxonomy attribute (softness, ...) or
    attributes (JSON). Columns an export adds are ignored. A file with any bad row imports
    nothing; every bad row is listed (CSV rows are numbered with the header as row 1).
    """
    from terrainlog.labels.io import import_labels

    done = import_labels(
        open_store(args),
        args.file,
        author=_author(args),
        origin=args.origin,
        dry_run=args.dry_run,
    )
    if args.json:
        print_json(
            {
                "file": str(args.file),
                "dry_run": args.dry_run,
                "events": done.events,
                "cleared": done.cleared,
            }
        )
        return 0
    verb = "would append" if args.dry_run else "appended"
    print(f"{args.file}: {verb} {done.events} label events ({done.cleared} clearing)")
    return 0


def _export(args: argparse.Namespace) -> int:
    """export labels to a CSV or Parquet file

    Write the current label of every labelled segment (or, with --all-events, every event),
    with the terrain class and the segment's log id, log name, kind, member and start/end
    time (ns).
    """
    from terrainlog.labels.io import export_labels

    if args.all_events and args.rule:
        raise TerrainlogError("--all-events writes every event; it takes no --rule")
    rows = export_labels(
        open_store(args),
        args.output,
        fmt=args.format,
        rule=args.rule or "latest",
        all_events=args.all_events,
    )
    what = "label events" if args.all_events else f"current labels (rule {args.rule or 'latest'})"
    if args.json:
        print_json(
            {
                "output": str(args.output),
                "rows": rows,
                "all_events": args.all_events,
                "rule": None if args.all_events else args.rule or "latest",
            }
        )
        return 0
    print(f"{args.output}: {rows} {what}")
    return 0


def _list(args: argparse.Namespace) -> int:
    """list the current labels

    The current label of every labelled segment, or counts per terrain.
    """
    import pyarrow.compute as pc

    from terrainlog.labels.events import current_labels, label_counts

    store = open_store(args)
    log_id = None if args.log is None else find_log(store, args.log)["log_id"]
    current = current_labels(store, args.rule)
    if args.kind:
        current = current.filter(pc.equal(current.column("kind"), args.kind))
    if log_id is not None:
        current = current.filter(pc.equal(current.column("log_id"), log_id))
    if args.counts:
        return _print_counts(label_counts(current), current, as_json=args.json)
    rows = current.to_pylist()
    if args.json:
        print_json_lines(rows)
        return 0
    for r in rows:
        confidence = "" if r["confidence"] is None else f" ({r['confidence']:.2f})"
        print(f"{segment_text(r)} {r['label']:12} {r['class'] or '-':14} {r['origin']}{confidence}")
    print(f"{len(rows)} labelled segments (rule {args.rule})")
    return 0


def _print_counts(counts: list[tuple[str, int]], current: pa.Table, *, as_json: bool) -> int:
    classes = dict(
        zip(current.column("label").to_pylist(), current.column("class").to_pylist(), strict=True)
    )
    if as_json:
        print_json_lines(
            {"label": label, "class": classes.get(label), "segments": count}
            for label, count in counts
        )
        return 0
    width = max([len(label) for label, _ in counts] + [5])
    for label, count in counts:
        print(f"{label:{width}}  {classes.get(label) or '-':14} {count}")
    print(f"{sum(c for _, c in counts)} labelled segments")
    return 0


def _history(args: argparse.Namespace) -> int:
    """every label event of one segment

    The label events of one segment, oldest first.
    """
    from terrainlog.labels.events import label_history

    rows = label_history(open_store(args), args.segment_id).to_pylist()
    if not rows:
        raise TerrainlogError(f"{args.store}: no label events for segment {args.segment_id!r}")
    for r in rows:
        if args.json:
            print_json_lines([r])
            continue
        label = r["label"] or "(cleared)"
        confidence = "" if r["confidence"] is None else f" confidence {r['confidence']:.2f}"
        extra = "".join(f"  {k}: {r[k]}" for k in ("attributes", "note") if r[k])
        print(
            f"{r['time'].isoformat()}  {label:12} {r['origin']:8} {r['author']}{confidence}{extra}"
        )
    return 0


def _taxonomy(args: argparse.Namespace) -> int:
    """show, check, set or extend the store's terrain taxonomy

    Print the store's taxonomy (as `list` does): terrains by class and the terrain
    attributes with units and ranges. --check validates a taxonomy file (and, where the
    store exists, that it holds every label the store's events use); --set also makes it the
    store's. `add NAME... [--class C]` adds terrains; `list [--json]` prints it.
    """
    from terrainlog.labels.taxonomy import load_taxonomy

    if args.check or args.set:
        taxonomy = load_taxonomy(args.check or args.set)
        if not args.json:
            print(f"{taxonomy.path}: valid taxonomy {_summary(taxonomy)}")
        _check_store_labels(args, taxonomy)
        installed = _install(args) if args.set else None
        if args.json:
            print_json(
                {
                    "path": str(taxonomy.path),
                    "valid": True,
                    "name": taxonomy.name,
                    "classes": sorted(taxonomy.classes),
                    "terrains": {n: t.terrain_class for n, t in sorted(taxonomy.terrains.items())},
                    "attributes": sorted(taxonomy.attributes),
                    "installed": installed,
                }
            )
        return 0
    if args.json:
        return _taxonomy_list(args)
    return _print_taxonomy(args)


def _check_store_labels(args: argparse.Namespace, taxonomy: Taxonomy) -> None:
    from terrainlog.labels.events import LabelError, labels_outside
    from terrainlog.store import Store

    if not Store.exists(args.store):
        if args.set:
            open_store(args)  # raises: not a store
        return
    outside = labels_outside(open_store(args), taxonomy)
    if outside:
        raise LabelError(
            f"{taxonomy.path}: lacks terrains the label events of {args.store} use",
            [f"{label} ({count} events)" for label, count in outside.items()],
        )


def _install(args: argparse.Namespace) -> str:
    """Install --set FILE as the store's taxonomy; returns where it now is."""
    from terrainlog.labels.taxonomy import install_taxonomy

    taxonomy = install_taxonomy(open_store(args), args.set)
    if not args.json:
        print(f"{taxonomy.path}: now the store's taxonomy")
    return str(taxonomy.path)


def _summary(taxonomy: Taxonomy) -> str:
    return (
        f"{taxonomy.name!r}: {len(taxonomy.terrains)} terrains in {len(taxonomy.classes)} "
        f"classes; attributes: {taxonomy.attributes_text()}"
    )


def _print_taxonomy(args: argparse.Namespace) -> int:
    from terrainlog.labels.taxonomy import taxonomy_lines

    print("\n".join(taxonomy_lines(open_store(args))))
    return 0


def _taxonomy_list(args: argparse.Namespace) -> int:
    """list the store's terrain taxonomy

    Terrains by class and the terrain attributes with units and ranges, from
    <store>/taxonomy.yaml or the builtin default where the store has none.
    """

    from terrainlog.labels.taxonomy import taxonomy_json

    if args.json:
        print_json(taxonomy_json(open_store(args)), indent=2)
        return 0
    return _print_taxonomy(args)


def _taxonomy_add(args: argparse.Namespace) -> int:
    """add terrains to the store's taxonomy

    Each NAME becomes a terrain of <store>/taxonomy.yaml (the builtin taxonomy, extended,
    where the store has none yet). Without --class, a terrain the builtin knows takes the
    builtin's class, any other the class unclassified; --class on an unclassified terrain
    moves it. The file is rewritten atomically under the store's lock.
    """
    import shlex

    from terrainlog.labels.taxonomy import UNCLASSIFIED, add_terrains, store_taxonomy

    store = open_store(args)
    edit = add_terrains(store, args.names, terrain_class=args.terrain_class)
    classes = {name: t.terrain_class for name, t in store_taxonomy(store).terrains.items()}
    if args.json:
        print_json(
            {
                "path": str(edit.path),
                "added": dict(edit.added),
                "moved": dict(edit.moved),
                "present": {name: classes[name] for name in edit.present},
                "changed": edit.changed,
            }
        )
        return 0
    for name, terrain_class in edit.added.items():
        print(f"added {name} ({terrain_class})")
    for name, terrain_class in edit.moved.items():
        print(f"moved {name} to {terrain_class}")
    for name in edit.present:
        print(f"{name}: already there ({classes[name]})")
    verdict = f"{len(edit.added)} added, {len(edit.moved)} moved" if edit.changed else "unchanged"
    print(f"{edit.path}: {verdict}")
    loose = sorted(n for n in args.names if classes.get(n) == UNCLASSIFIED)
    if loose:
        print(
            f"give {', '.join(loose)} a class: terrainlog labels taxonomy add "
            f"{' '.join(loose)} --class CLASS --store {shlex.quote(str(args.store))}"
        )
    return 0


def _agreement(args: argparse.Namespace) -> int:
    """agreement between labellers

    Per author, the segments they label now and their label events; per pair of authors,
    the segments both label, how many they label the same, the observed agreement and
    Cohen's kappa; and how many segments people label differently (open, or settled by a
    review). A person's label is their latest human event on a segment.
    """
    from terrainlog.labels.agreement import agreement_report
    from terrainlog.labels.events import read_events

    report = agreement_report(read_events(open_store(args)))
    if args.json:
        print_json(report.as_json())
        return 0
    if not report.authors:
        print("no human label events: nothing to compare")
        return 0
    rows = [("author", "segments", "events")]
    rows += [(a.author, str(a.segments), str(a.events)) for a in report.authors]
    print("\n".join(format_rows(rows, right=True)))
    if report.pairs:
        pairs = [("authors", "segments", "agree", "observed", "kappa")]
        pairs += [
            (
                f"{p.author_a} / {p.author_b}",
                str(p.segments),
                str(p.agree),
                "-" if p.observed is None else f"{p.observed:.3f}",
                "-" if p.kappa is None else f"{p.kappa:.3f}",
            )
            for p in report.pairs
        ]
        print()
        print("\n".join(format_rows(pairs, right=True)))
    print(
        f"{report.disagreements} segments people label differently, "
        f"{report.settled} settled by a review"
    )
    return 0


def _disagreements(args: argparse.Namespace) -> int:
    """segments people label differently

    Every segment where people's current labels differ and no later review settled it
    (with --settled, those a review settled too): each author's latest label and time, and
    the review. Settle one with `labels add LABEL SEGMENT --origin review`.
    """
    from terrainlog.labels.agreement import disagreements
    from terrainlog.labels.events import read_events

    found = disagreements(read_events(open_store(args)), include_settled=args.settled)
    if args.json:
        print_json_lines(d.as_json() for d in found)
        return 0
    for d in found:
        said = "  ".join(
            f"{a.author} {a.label or '(cleared)'} {a.time:%Y-%m-%d %H:%M}" for a in d.labels
        )
        review = "" if d.review is None else f"  review: {d.review.author} {d.review.label}"
        state = "settled" if d.settled else "open"
        print(f"{d.segment_id:16}  {state:7}  {said}{review}")
    opened = sum(not d.settled for d in found)
    print(
        f"{opened} open disagreements"
        + (f", {len(found) - opened} settled" if args.settled else "")
    )
    return 0


def _span(args: argparse.Namespace) -> int:
    """label a time span of a log

    Label every segment of --kind that the span START..END (seconds from the log's first
    sample) covers by at least --min-overlap of its samples with LABEL (the covered share is
    the event's confidence), and record the span (tables/spans) so that `dataset create
    --segments spans` can cut windows from it. One store transaction; undo it with
    `labels span-undo SPAN_ID`.
    """
    from terrainlog.labels.spans import label_span

    store = open_store(args)
    log = find_log(store, args.log)
    action = label_span(
        store,
        log["log_id"],
        args.start,
        args.end,
        args.label,
        _author(args),
        kind=args.kind,
        origin=args.origin,
        note=args.note,
        min_overlap=args.min_overlap,
    )
    if args.json:
        print_json(action.as_json())
        return 0
    span = action.span
    print(
        f"span {span.span_id}: {span.label} over {args.start:g}..{args.end:g} s of "
        f"{log['name']} (samples {span.start_index}..{span.end_index}); "
        f"{len(action.segment_ids)} {args.kind} segments labelled (author {span.author})"
    )
    return 0


def _span_undo(args: argparse.Namespace) -> int:
    """undo a span

    Put back, as new events, the label every segment had before the span, where the span's
    label is still its label (segments relabelled since keep theirs); the undo is recorded
    as a span row of its own. History stays.
    """
    from terrainlog.labels.spans import undo_span

    action = undo_span(open_store(args), args.span_id, _author(args), note=args.note)
    if args.json:
        print_json(action.as_json())
        return 0
    kept = f"; {len(action.kept)} relabelled since, kept" if action.kept else ""
    print(
        f"span {args.span_id} undone: {len(action.segment_ids)} segments put back "
        f"(author {action.span.author}){kept}"
    )
    return 0


def _spans(args: argparse.Namespace) -> int:
    """list spans

    The spans that stand (not undone), oldest first; --all lists undone spans and the undo
    rows too.
    """
    from terrainlog.labels.spans import active_spans, read_spans

    store = open_store(args)
    log_id = None if args.log is None else find_log(store, args.log)["log_id"]
    spans = read_spans(store, log_id) if args.all else active_spans(store, log_id)
    if args.json:
        print_json_lines(s.as_json() for s in spans)
        return 0
    rows = [("span", "log", "samples", "label", "kind", "author", "segments", "undoes")]
    rows += [
        (
            s.span_id,
            s.log_id,
            f"{s.start_index}..{s.end_index}",
            s.label or "-",
            s.kind,
            s.author,
            str(len(s.event_ids)),
            s.undoes or "-",
        )
        for s in spans
    ]
    if spans:
        print("\n".join(format_rows(rows)))
    print(plural(len(spans), "span"))
    return 0
