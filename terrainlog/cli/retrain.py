"""`terrainlog retrain`: retrain a model when its labels or segments moved (once, or --every)."""

from __future__ import annotations

import argparse
import os
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from terrainlog.cli.common import Subcommands, add_command, json_text, open_store
from terrainlog.cli.progress import Progress, add_progress_arg

__all__ = ["register"]

EPILOG = """a retrain does work only when the labels, segments or logs table moved past its cursor
(and the recipe then selects other segments, labels or folds) or the config changed; otherwise
it prints "nothing to do" and writes nothing. Exit 0 when it did its work or had none, 1 when
it failed (the current model stays; the on_failure hook runs) or another retrain holds the
store's lock (it names the pid). --every runs until SIGTERM or SIGINT, logging every cycle.
See docs/retraining.md for the config, the promotion rule and scheduling.
"""


def register(commands: Subcommands) -> None:
    parser = add_command(
        commands, _retrain, store=True, json="print the outcome as JSON", epilog=EPILOG
    )
    parser.add_argument("--config", type=Path, required=True, help="the retrain.yaml to run")
    parser.add_argument(
        "--every",
        metavar="INTERVAL",
        help="run as a loop, a retrain every INTERVAL (30s, 15m, 1h, 1d) until SIGTERM",
    )
    parser.add_argument(
        "--wait",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="wait this long for a running retrain of the store (default 0: exit at once)",
    )
    parser.add_argument("--cycles", type=int, help=argparse.SUPPRESS)  # tests: stop after N
    add_progress_arg(parser)  # a bar for one retrain; --every logs its cycles instead


def _log(text: str, bar: Progress | None = None) -> None:
    stamp = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    if bar is not None:
        bar.say(f"{stamp} retrain: {text}")
    else:
        print(f"{stamp} retrain: {text}", file=sys.stderr, flush=True)


def _print(outcome: Any, as_json: bool) -> None:
    if as_json:
        print(json_text(outcome.as_json()), flush=True)
        return
    print(outcome.message)
    if outcome.did_work:
        for c in outcome.candidates:
            score = "failed" if c["score"] is None else f"{c['score']:.3f}"
            print(f"  {c['pipeline']:20} run {c['run_id'] or '-':13} {score}")
        if outcome.report:
            print(f"report: {outcome.report / 'report.html'}")
        if outcome.predicted:
            print(f"{outcome.predicted} segments labelled by run {outcome.current_run}")
    print(f"took {outcome.seconds:.1f} s", flush=True)


def _retrain(args: argparse.Namespace) -> int:
    """retrain a model when its inputs moved

    Read the retrain config (dataset recipe, candidate pipelines, metric and promotion
    rule); if the store's labels or segments moved since the last retrain, or the config
    changed, record a new dataset version, train every candidate on its run-wise folds,
    promote the best challenger only if it beats the current model by the margin, write a
    report and let the current model label the segments.
    """
    from terrainlog.retrain import load_config, parse_interval, retrain
    from terrainlog.retrain.schedule import run_every

    if args.every is None:
        config = load_config(args.config)
        store = open_store(args)
        with Progress(args, "step") as bar:
            outcome = retrain(
                store,
                config,
                wait=args.wait,
                progress=lambda text: _log(text, bar),
                on_step=bar.step,
            )
        _print(outcome, args.json)
        return 0
    interval = parse_interval(args.every)
    load_config(args.config)  # a broken config fails at start, not in the first cycle
    open_store(args)
    _log(f"every {args.every}: {args.config} on {args.store}")
    _cycles, signalled = run_every(
        args.store,
        args.config,
        interval,
        wait=args.wait,
        cycles=args.cycles,
        say=_log,
        report=lambda outcome: _print(outcome, args.json),
    )
    if signalled:
        # Stopped by SIGTERM/SIGINT: every write is committed or rolled back by now, so skip
        # the interpreter's teardown (native thread pools can hold it for seconds) and stop
        # within the second a container runtime expects.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0
