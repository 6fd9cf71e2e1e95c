"""`terrainlog models list|show|promote|rollback`: the current model per name and its history."""

from __future__ import annotations

import argparse
from typing import Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    add_group,
    author_name,
    open_store,
    plural,
    print_json,
    print_json_lines,
    print_rows,
)

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "models",
        """the current model per name, its history, promotion and rollback

        Models are named by their retrain config; each name has a current run, changed by
        retrains (promote, refresh) or by hand (promote, rollback), every change an event.""",
    )
    add_command(actions, _list, store=True, json="one JSON object per model")
    show = add_command(actions, _show, store=True, json="print the events and records as JSON")
    show.add_argument("name", metavar="NAME")
    promote = add_command(actions, _promote, store=True, json="print the event as JSON")
    promote.add_argument("name", metavar="NAME")
    promote.add_argument("run", metavar="RUN")
    promote.add_argument(
        "--create", action="store_true", help="start model NAME if no model has that name yet"
    )
    _change_options(promote)
    rollback = add_command(actions, _rollback, store=True, json="print the event as JSON")
    rollback.add_argument("name", metavar="NAME")
    rollback.add_argument("--to", metavar="RUN", help="this run (default: the one before)")
    _change_options(rollback)


def _change_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--reason", default="", help="why (recorded with the event)")
    parser.add_argument("--author", help="who (default: $TERRAINLOG_AUTHOR or the login name)")
    parser.add_argument(
        "--wait", type=float, default=0.0, metavar="SECONDS", help="wait for a running retrain"
    )


def _list(args: argparse.Namespace) -> int:
    """list the models and their current runs"""
    from terrainlog.retrain.models import models_summary

    summaries = models_summary(open_store(args))
    if args.json:
        print_json_lines(s.as_json() for s in summaries)
        return 0
    if not summaries:
        print("no models yet: `terrainlog retrain --config retrain.yaml` makes one")
        return 0
    rows = [("model", "current run", "pipeline", "dataset", "macro-F1", "since", "by", "retrains")]
    for s in summaries:
        row = s.as_json()
        f1 = "-" if row["macro_f1"] is None else f"{row['macro_f1']:.3f}"
        since = s.current.time.strftime("%Y-%m-%d %H:%M") if s.current else "-"
        rows.append(
            (
                s.name,
                row["run_id"] or "-",
                row["pipeline"] or "-",
                row["dataset"] or "-",
                f1,
                since,
                row["action"] or "-",
                str(s.retrains),
            )
        )
    print_rows(rows)
    return 0


def _show(args: argparse.Namespace) -> int:
    """show a model's history: its events and its retrains

    The model's events (promotions, refreshes, rollbacks), its retrain records, and the
    versions of its datasets that no record names: made by a retrain that failed (or was cut
    off before its record), or by hand.
    """
    from terrainlog.retrain.models import model_failures, model_history

    store = open_store(args)
    events, records = model_history(store, args.name)
    failures = model_failures(store, args.name)
    unrecorded = _unrecorded_versions(store, args.name, records, failures)
    if args.json:
        print_json_lines(
            [
                *({"type": "event", **e.__dict__} for e in events),
                *({"type": "retrain", **r} for r in records),
                *({"type": "failure", **f} for f in failures),
                *({"type": "unrecorded_dataset", "dataset": ref} for ref in unrecorded),
            ]
        )
        return 0
    print(
        f"model {args.name}: {plural(len(events), 'event')}, {plural(len(records), 'retrain')}"
        + (f", {plural(len(failures), 'failed retrain')}" if failures else "")
    )
    if events:
        _print_events(events)
        _print_selections(store, [e.run_id for e in events])
    if records:
        _print_records(records)
    for f in failures:
        print(f"\nfailed {f['time'].strftime('%Y-%m-%d %H:%M:%S')} on {f['dataset']}: {f['error']}")
    if unrecorded:
        print(
            f"\ndataset versions no retrain record names (a retrain that failed or was cut "
            f"off made them, or a `dataset create`): {', '.join(unrecorded)}"
        )
    return 0


def _print_events(events: list[Any]) -> None:
    rows = [("seq", "time", "action", "run", "previous", "by", "reason")]
    for e in events:
        rows.append(
            (
                str(e.seq),
                e.time.strftime("%Y-%m-%d %H:%M:%S"),
                e.action,
                e.run_id,
                e.previous_run or "-",
                e.author,
                e.reason,
            )
        )
    print_rows(rows)


def _print_selections(store: Any, run_ids: list[str]) -> None:
    """The channel groups of the events' runs trained with --select-channels."""
    from terrainlog.jobs.train import run_selection
    from terrainlog.models.channel_select import selection_lines

    wanted = set(run_ids)
    rows = store.runs.read().to_pylist() if store.runs.exists() and wanted else []
    for row in rows:
        lines = selection_lines(run_selection(row)) if row["run_id"] in wanted else []
        if lines:
            print(f"\nrun {row['run_id']}: {lines[0]}")


def _print_records(records: list[dict[str, Any]]) -> None:
    print()
    rows = [("retrain", "finished", "dataset", "decision", "champion", "challenger", "current")]
    for r in records:
        rows.append(
            (
                r["retrain_id"],
                r["finished_at"].strftime("%Y-%m-%d %H:%M:%S"),
                r["dataset"],
                r["decision"],
                _scored(r["champion_refit_run"], r["champion_score"]),
                _scored(r["challenger_run"], r["challenger_score"]),
                r["current_run"] or "-",
            )
        )
    print_rows(rows)


def _unrecorded_versions(
    store: Any, model: str, records: list[dict[str, Any]], failures: list[dict[str, Any]]
) -> list[str]:
    """The versions that none of the model's records names, oldest first, of the datasets
    its retrains used or failed on, and of the dataset named as the model (a retrain's
    default, which a retrain cut off before its record or its failure leaves)."""
    from terrainlog.datasets.catalog import Catalog

    named = {r["dataset"] for r in records}
    used = named | {f["dataset"] for f in failures if f["dataset"]}
    catalog = Catalog(store)
    return [
        v.ref
        for name in sorted({ref.partition("@")[0] for ref in used} | {model})
        for v in catalog.versions_of(name)
        if v.ref not in named
    ]


def _scored(run: str | None, score: float | None) -> str:
    return "-" if run is None else f"{run} ({'-' if score is None else f'{score:.3f}'})"


def _promote(args: argparse.Namespace) -> int:
    """make a run the current model of NAME, by hand (a recorded event)"""
    from terrainlog.models.persist import load_run_model
    from terrainlog.retrain.models import promote_run
    from terrainlog.retrain.records import RetrainTables

    store = open_store(args)
    load_run_model(store, RetrainTables(store).run_row(args.run))  # as predict would read it
    event = promote_run(
        store,
        args.name,
        args.run,
        reason=args.reason,
        author=author_name(args.author),
        wait=args.wait,
        create=args.create,
    )
    if args.json:
        print_json(event.__dict__)
        return 0
    print(f"model {event.name}: run {event.run_id} is current (was {event.previous_run or 'none'})")
    return 0


def _rollback(args: argparse.Namespace) -> int:
    """make the previous run (or --to RUN) the current model of NAME again (a recorded event)"""
    from terrainlog.retrain.models import rollback

    event = rollback(
        open_store(args),
        args.name,
        to=args.to,
        reason=args.reason,
        author=author_name(args.author),
        wait=args.wait,
    )
    if args.json:
        print_json(event.__dict__)
        return 0
    print(
        f"model {event.name}: rolled back to run {event.run_id} "
        f"(was {event.previous_run or 'none'})"
    )
    return 0
