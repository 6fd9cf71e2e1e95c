"""`terrainlog ablation`: pipelines on named sensor groups of a dataset version, one table."""

from __future__ import annotations

import argparse

from terrainlog.cli.common import Subcommands, add_command, json_text, key_values, open_store
from terrainlog.cli.progress import Progress, add_progress_arg

__all__ = ["register"]

_EPILOG = """\
examples (the simulator's quadruped, a dataset of 7.5 s windows with step targets):
  terrainlog ablation --dataset quad@1 --pipelines puppy-lr,puppy-rc \\
      --group touch='taxels/*.normal_*' --group joints='joints/*.position' \\
      --group imu='imu/*' --group minimal='taxels/*.normal_*,joints/*.position,imu/*'
  terrainlog ablation --dataset quad@1 --pipelines puppy-rc --param puppy-rc:n_nodes=50 ...
"""


def register(commands: Subcommands) -> None:
    parser = add_command(
        commands, _ablation, store=True, json="print the table as JSON", epilog=_EPILOG
    )
    parser.add_argument("--dataset", required=True, help="NAME@N or NAME@TAG")
    parser.add_argument("--pipelines", required=True, help="comma-separated registered pipelines")
    parser.add_argument(
        "--group",
        action="append",
        default=[],
        required=True,
        metavar="NAME=PATTERN[,PATTERN]",
        help="a sensor group: channel/field globs of the dataset's rows (repeatable)",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="PIPELINE:KEY=VALUE",
        help="a parameter of one pipeline (repeatable)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--allow-untestable",
        action="store_true",
        help="leave unscored, in each fold, the segments of classes its training part lacks",
    )
    add_progress_arg(parser)


def _pipeline_params(items: list[str], pipelines: list[str]) -> dict[str, dict[str, str]]:
    from terrainlog.jobs.ablation import AblationError

    out: dict[str, dict[str, str]] = {}
    for item in items:
        pipeline, sep, rest = item.partition(":")
        if not sep or pipeline not in pipelines:
            raise AblationError(
                f"--param {item!r}: expected PIPELINE:KEY=VALUE with PIPELINE one of "
                f"{', '.join(pipelines)}"
            )
        out.setdefault(pipeline, {}).update(key_values([rest]))
    return out


def _ablation(args: argparse.Namespace) -> int:
    """score pipelines on named sensor groups of a dataset (the seed's tables III and V)

    For every --group (channel/field globs of the dataset version's rows) and every
    pipeline, fit one model per fold of the version's split on the group's rows and print
    the share of time steps right on the training parts and on the held-out folds, and of
    held-out segments right. Nothing is written to the store.
    """
    from terrainlog.jobs.ablation import parse_group, run_ablation

    pipelines = [p.strip() for p in args.pipelines.split(",") if p.strip()]
    store = open_store(args)
    with Progress(args, "cell") as bar:
        table = run_ablation(
            store,
            args.dataset,
            pipelines,
            [parse_group(text) for text in args.group],
            params=_pipeline_params(args.param, pipelines),
            seed=args.seed,
            allow_untestable=args.allow_untestable,
            progress=bar.say,
            on_step=bar.step,
        )
    print(json_text(table.as_json(), indent=2) if args.json else table.text())
    return 0
