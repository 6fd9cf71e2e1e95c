"""`terrainlog pipelines|train|evaluate|report|predict`: the training jobs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    json_text,
    key_values,
    log_ids_arg,
    open_store,
    param_arg,
    plural,
    print_json,
    print_json_lines,
    print_rows,
)
from terrainlog.cli.progress import Progress, add_progress_arg
from terrainlog.engine.base import describe_engine
from terrainlog.engine.cli import add_engine_args, engine_from_args

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    pipes = add_command(commands, _pipelines, json="one JSON object per pipeline")
    pipes.add_argument(
        "names", nargs="*", metavar="PIPELINE", help="describe these in full (default: list all)"
    )
    _train_parser(commands)
    evaluate = add_command(commands, _evaluate, store=True, json="print the comparison as JSON")
    evaluate.add_argument("runs", nargs="+", metavar="RUN")
    report = add_command(commands, _report, store=True, json="print the files written as JSON")
    report.add_argument("runs", nargs="+", metavar="RUN")
    report.add_argument("--out", type=Path, default=Path("report"), help="output folder")
    runs = add_command(commands, _runs, store=True, json="one JSON object per run")
    runs.add_argument("--dataset", help="only runs on this dataset (NAME or NAME@N)")
    runs.add_argument("--pipeline", help="only runs of this pipeline")
    predict = add_command(commands, _predict, store=True, json="print the outcome as JSON")
    predict.add_argument("--run", required=True)
    predict.add_argument(
        "logs", nargs="*", metavar="LOG", help="log names or id prefixes (default: every log)"
    )
    add_progress_arg(predict)


class _ListPipelines(argparse.Action):
    """`train --list`: print the pipelines and exit, like --help."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        _print_pipelines([], as_json=False)
        parser.exit()


def _train_parser(commands: Subcommands) -> None:
    train = add_command(commands, _train, store=True, json="print the run as JSON")
    train.add_argument("--list", action=_ListPipelines, help="list the pipelines and exit")
    train.add_argument("--dataset", required=True, help="NAME@N or NAME@TAG")
    train.add_argument(
        "--pipeline", required=True, help="a registered pipeline (see `terrainlog pipelines`)"
    )
    param_arg(train, "a pipeline parameter (repeatable; see `terrainlog pipelines`)")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument(
        "--allow-untestable",
        action="store_true",
        help="score a split in which a fold tests a class its training part lacks (a class "
        "in fewer groups than folds): that class's segments in that fold are predicted but "
        "not scored, and the run and its report name them",
    )
    train.add_argument(
        "--calibrate",
        choices=("none", "temperature", "isotonic"),
        default="none",
        help="calibrate the confidences on inner folds: temperature (temperature scaling with "
        "a class bias) or isotonic; the run records the calibrator and predict applies it "
        "(default none; costs k(k-1)/2 more fits for k folds)",
    )
    train.add_argument(
        "--smooth",
        choices=("none", "hmm", "hmm-online"),
        default="none",
        help="smooth each run's consecutive segments with an HMM whose transitions are "
        "learned from the training runs: hmm (forward-backward, offline) or hmm-online "
        "(forward filtering); scored beside the unsmoothed predictions (default none)",
    )
    train.add_argument(
        "--select-channels",
        choices=("none", "forward", "backward"),
        default="none",
        help="choose the channel groups (imu, taxels, wheels, ...) each fit uses on run-wise "
        "inner folds of its own training part: forward (add the best group while it helps) "
        "or backward (drop the least useful while that does not hurt); the run records the "
        "groups each fold and the final model chose (default none: every channel; costs up "
        "to --select-folds x G(G+1)/2 more fits per fit for G groups)",
    )
    train.add_argument(
        "--select-folds",
        type=int,
        default=3,
        help="run-wise inner folds of --select-channels (default 3)",
    )
    add_engine_args(train, "the folds, the final fit and CMA-ES candidates run")
    add_progress_arg(train)


def _print_pipelines(names: list[str], *, as_json: bool) -> None:
    """One line per pipeline; in full (channels, confidence, parameters) those `names`."""
    from terrainlog.models.registry import describe_pipeline, describe_pipelines, pipelines_text

    infos = [describe_pipeline(n) for n in names] if names else describe_pipelines()
    if as_json:
        print_json_lines(info.as_json() for info in infos)
    elif names:
        print(pipelines_text(infos))
    else:
        print_rows([(i.name, i.description) for i in infos])
        print("\n`terrainlog pipelines NAME` shows a pipeline's channels and parameters")


def _pipelines(args: argparse.Namespace) -> int:
    """list the training pipelines and their parameters

    Every registered pipeline with what it does, the channels it needs and each parameter
    (--param KEY=VALUE of train) with its type, default and meaning. Without names, one line
    per pipeline.
    """
    _print_pipelines(args.names, as_json=args.json)
    return 0


def _runs(args: argparse.Namespace) -> int:
    """list the training runs in the store

    Every recorded run, newest last, with its dataset version, pipeline, pooled out-of-fold
    scores, the engine its folds ran on (local or ray, the Ray cluster's address, workers)
    and split; the run ids are what evaluate, report and predict take.
    """
    from terrainlog.jobs.train import run_engine

    store = open_store(args)
    rows = store.runs.read().to_pylist() if store.runs.exists() else []
    if args.dataset:
        rows = [
            r
            for r in rows
            if r["dataset"] in (args.dataset,) or r["dataset"].split("@")[0] == args.dataset
        ]
    if args.pipeline:
        rows = [r for r in rows if r["pipeline"] == args.pipeline]
    rows.sort(key=lambda r: r["created_at"])
    if args.json:
        print_json_lines(
            {**{k: v for k, v in r.items() if k != "fold_metrics"}, "engine": run_engine(r)}
            for r in rows
        )
        return 0
    table = [("run", "created", "dataset", "pipeline", "accuracy", "macro-F1", "engine", "split")]
    for r in rows:
        metrics = json.loads(r["metrics"])
        table.append(
            (
                r["run_id"],
                f"{r['created_at']:%Y-%m-%d %H:%M}",
                r["dataset"],
                r["pipeline"],
                f"{metrics.get('accuracy', float('nan')):.3f}",
                f"{metrics.get('macro_f1', float('nan')):.3f}",
                describe_engine(run_engine(r)),
                r["split"].split(";")[0],
            )
        )
    print_rows(table)
    print(plural(len(rows), "run"))
    return 0


def _train(args: argparse.Namespace) -> int:
    """fit and evaluate a pipeline on a dataset version

    Fit PIPELINE on every fold of the dataset version's split (run-wise unless the version
    was made otherwise), score the out-of-fold predictions, fit a final model on everything,
    and record the run, its model and its predictions in the store. Segments with invalid
    samples are left out; a pipeline's rate_hz is the version's sample rate unless given.
    With --engine ray the folds and the final fit are Ray tasks (the same metrics: each fold
    is seeded from --seed and its number).
    """
    from terrainlog.jobs.train import result_line, train

    store = open_store(args)
    engine = engine_from_args(args)
    bar = Progress(args, "fit")
    try:
        result = train(
            store,
            args.dataset,
            args.pipeline,
            key_values(args.param),
            seed=args.seed,
            allow_untestable=args.allow_untestable,
            progress=lambda step: bar.say(f"  {step}"),
            engine=engine if args.engine != "local" else None,
            on_step=bar.step,
            calibrate=args.calibrate,
            smooth=args.smooth,
            select_channels=args.select_channels,
            select_folds=args.select_folds,
        )
    finally:
        bar.close()
        engine.close()
    summary = {
        "run_id": result.run_id,
        "dataset": result.dataset,
        "pipeline": result.pipeline,
        "accuracy": result.metrics.accuracy,
        "macro_f1": result.metrics.macro_f1,
        "fit_seconds": result.fit_seconds,
        "fit_cpu_seconds": result.fit_cpu_seconds,
        "macro_f1_classes": list(result.metrics.averaged),
        "untestable": [u.as_json() for u in result.untestable],
        "left_out_invalid": result.left_out_invalid,
        "engine": result.engine,  # the record, as `runs` and `evaluate` give it
        "calibration": result.calibration,
        "smoothing": result.smoothing,
        "channel_selection": result.selection,
    }
    print(json_text(summary) if args.json else result_line(result))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    """re-score runs and compare them

    Re-score runs from their stored out-of-fold predictions and print them side by side.
    Runs compare when their dataset versions hold the same segments with the same labels in
    the same folds (the same version, or versions with other channels of the same segments);
    otherwise the command names what differs.
    """
    from terrainlog.jobs.report import compare, load_runs

    runs = load_runs(open_store(args), args.runs)
    text = compare(runs)  # refuses runs that do not compare
    if args.json:
        print_json(_comparison_json(runs))
    else:
        print(text)
    return 0


def _comparison_json(runs: list[Any]) -> dict[str, Any]:
    """`evaluate --json`: the runs' re-scored metrics, one object per run (`untestable` and
    `engine` as `train --json` gives them: the recorded objects)."""
    import numpy as np

    from terrainlog.jobs.train import run_engine

    out = []
    for r in runs:
        accs = [f.accuracy for f in r.folds]
        out.append(
            {
                "run_id": r.run_id,
                "dataset": r.dataset,
                "pipeline": r.row["pipeline"],
                "accuracy": r.metrics.accuracy,
                "macro_f1": r.metrics.macro_f1,
                "fold_accuracy_mean": float(np.mean(accs)) if accs else None,
                "fold_accuracy_sd": float(np.std(accs)) if accs else None,
                "fit_seconds": r.row["fit_seconds"],
                "fit_cpu_seconds": r.fit_cpu_seconds,
                "step_accuracy": None if r.steps is None else r.steps.accuracy,
                "smoothed_accuracy": None if r.smoothed is None else r.smoothed.accuracy,
                "ece": r.ece,
                "ece_calibrated": r.ece_calibrated,
                "scored": r.scored,
                "unscored": r.unscored,
                "untestable": json.loads(r.row["metrics"]).get("untestable", []),
                "left_out_invalid": r.left_out_invalid,
                "engine": run_engine(r.row),
                "metrics": r.metrics.as_json(),
            }
        )
    datasets = list(dict.fromkeys(r.dataset for r in runs))
    return {"datasets": datasets, "split": runs[0].row["split"], "runs": out}


def _report(args: argparse.Namespace) -> int:
    """write an HTML and markdown report of runs

    Metrics table and per-class precision, recall, specificity and F1 in both files; the
    confusion matrices and the pipelines' own plots in report.html. Written to --out
    (default ./report).
    """
    from terrainlog.jobs.report import load_runs, write_report

    store = open_store(args)
    html_path, md_path = write_report(store, load_runs(store, args.runs), args.out)
    if args.json:
        print_json({"html": str(html_path), "markdown": str(md_path), "runs": args.runs})
    else:
        print(f"wrote {html_path} and {md_path}")
    return 0


def _predict(args: argparse.Namespace) -> int:
    """label segments with a trained model

    Append model:<run> label events with a confidence in [0, 1] (the class probability, or
    the softmax of the decision function: see `terrainlog pipelines`) for the segments of
    the run's kind in the given logs (default: every log). Segments with invalid samples
    are left out, as train leaves them out.
    """
    from terrainlog.jobs.predict import predict

    store = open_store(args)
    with Progress(args, "phase") as bar:
        count = predict(
            store,
            args.run,
            log_ids_arg(store, args.logs) or None,
            progress=lambda step: bar.say(f"  {step}"),
            on_step=bar.step,
        )
    if args.json:
        print_json({"run": args.run, "labelled": count})
    else:
        print(f"{count} segments labelled by run {args.run}")
    return 0
