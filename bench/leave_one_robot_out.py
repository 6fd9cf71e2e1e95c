"""Leave-one-robot-out on SYNTHETIC hexapods, beside run-wise folds on the same segments.

Simulates four hexapods that differ in body mass, gait (frequency, duty factor, speed),
sensor gains and noise (`terrainlog simulate --mass --gait-hz --duty --speed --gain
--noise`), `--runs` logs of each (other seeds) on asphalt, sand, ice and grass, ingests them
with the builtin profile `sim-hexapod` into one store and makes one dataset version:
force-threshold contact segments resampled to 69 samples, labelled by the simulator's
terrain under the body, `--channels` (default: every channel), 4 run-wise folds. On those
segments each pipeline is scored twice, pooled out of fold:

- run-wise: the version's 4 folds (each fold holds runs of several robots);
- leave-one-robot-out: 4 folds, one per robot: fitted on three robots, scored on the fourth.

Each fit gets the run ids (its inner splits are run-wise). `--select` fits with channel
groups chosen on inner folds of the fit's own training runs (`models/channel_select.py`),
`--param KEY=VALUE` passes pipeline parameters to every pipeline that declares them;
`--param per_log=centre|standard` also normalises each log's rows by its own statistics
before the folds, as `train` does (`models/per_log.py`).
Nothing is asserted; the goal (issue 26) is leave-one-robot-out within 5 points of run-wise.

    python bench/leave_one_robot_out.py [--duration 60] [--runs 2] [--pipelines a,b]
        [--channels taxels,joints] [--select forward] [--param KEY=VALUE]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import machine, print_table, write_json

TERRAINS = "asphalt,sand,ice,grass"
# name: simulate's arguments (mass kg, gait Hz, duty, speed m/s, noise, sensor gains)
ROBOTS: dict[str, dict[str, Any]] = {
    "A": {"mass_kg": 6.0, "gait_hz": 1.0, "duty": 0.6, "speed_mps": 0.25, "noise": 1.0},
    "B": {
        "mass_kg": 8.0, "gait_hz": 1.2, "duty": 0.55, "speed_mps": 0.3, "noise": 1.3,
        "gains": {"taxels": 1.2, "wrench": 0.9, "imu": 1.1},
    },
    "C": {
        "mass_kg": 4.5, "gait_hz": 0.85, "duty": 0.65, "speed_mps": 0.2, "noise": 0.8,
        "gains": {"taxels": 0.85, "joints": 1.2, "leg_accel": 0.9},
    },
    "D": {
        "mass_kg": 7.0, "gait_hz": 1.1, "duty": 0.6, "speed_mps": 0.28, "noise": 1.1,
        "gains": {"wrench": 1.15, "imu": 0.9, "joints": 0.85},
    },
}  # fmt: skip
PIPELINES = ("sailr-svm-puk", "minirocket", "quant")


def _store(tmp: Path, duration: float, runs: int, channels: str | None) -> Any:
    from terrainlog.cli import main
    from terrainlog.simulate import simulate
    from terrainlog.store import Store

    store = tmp / "store"
    for r, (robot, spec) in enumerate(ROBOTS.items()):
        for k in range(runs):
            seed = 100 * (r + 1) + k
            log = simulate(
                tmp / "sims", duration_s=duration, seed=seed, name=f"robot{robot}-run{k}",
                terrains=TERRAINS.split(","), **spec,
            )  # fmt: skip
            argv = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(store)]
            assert main([*argv, "--no-progress", "--jobs", "1"]) == 0
    argv = ["dataset", "create", "--store", str(store), "--segments", "contact", "--filter"]
    argv += ["param.rule==force_threshold", "--length", "69", "--folds", "4", "--no-progress"]
    argv += ["--channels", channels] if channels else []
    assert main([*argv, "robots"]) == 0
    return Store.open(store)


def _pooled(
    build: Any, X: Any, y: Any, runs: Any, folds: Any, *, select: str
) -> tuple[float, list[float], list[Any]]:
    """Pooled out-of-fold accuracy over `folds`, per-fold accuracies, per-fold choices."""
    from terrainlog.jobs.train import _fit
    from terrainlog.models.channel_select import fit_selected

    predicted = np.full(len(y), -1)
    per_fold, chosen = [], []
    for fold in sorted(set(folds.tolist())):
        train, test = folds != fold, folds == fold
        if select == "none":
            model = _fit(build(None), X[train], y[train], runs[train])
            chosen.append(None)
        else:
            model, selection = fit_selected(
                build, X[train], y[train], runs[train], build.names, method=select, fit=_fit
            )
            chosen.append(list(selection.groups))
        predicted[test] = model.predict(X[test])
        per_fold.append(float((predicted[test] == y[test]).mean()))
    return float((predicted == y).mean()), per_fold, chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per log")
    parser.add_argument("--runs", type=int, default=2, help="logs per robot")
    parser.add_argument("--pipelines", default=",".join(PIPELINES))
    parser.add_argument("--channels", help="dataset create --channels (default: every one)")
    parser.add_argument("--select", choices=("none", "forward", "backward"), default="none")
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()

    from terrainlog.datasets import load_dataset
    from terrainlog.models.registry import make_pipeline, pipeline_params

    given = dict(p.split("=", 1) for p in args.param)
    result: dict[str, Any] = {"machine": machine(), "args": vars(args), "robots": ROBOTS}
    with tempfile.TemporaryDirectory(prefix="terrainlog-loro-") as scratch:
        store = _store(Path(scratch), args.duration, args.runs, args.channels)
        data = load_dataset(store, "robots@1")
        keep = np.flatnonzero(data.valid.all(axis=1))
        names = np.asarray(data.segments.column("log_name").to_pylist())[keep]
        X, y, runs = np.array(data.X[keep]), np.array(data.y[keep]), np.array(data.groups[keep])
        run_folds = np.array(data.folds[keep])
    robot_of = np.asarray([n.split("-")[1][len("robot") :] for n in names])
    robot_fold = np.asarray([list(ROBOTS).index(r) for r in robot_of])
    print(f"{len(y)} stances of {len(set(runs.tolist()))} runs, {X.shape[1]} rows; per robot: "
          + ", ".join(f"{r} {int((robot_of == r).sum())}" for r in ROBOTS), flush=True)  # fmt: skip
    if given.get("per_log", "none") != "none":  # as train does, before any fold sees X
        from terrainlog.models.per_log import normalise_logs

        X = normalise_logs(X, runs, given["per_log"])
    rows, result["pipelines"] = [], {}
    for pipeline in args.pipelines.split(","):
        known = pipeline_params(pipeline)
        params = {k: v for k, v in given.items() if k in known}

        def build(row_names: Any, pipeline: str = pipeline, params: Any = params) -> Any:
            return make_pipeline(pipeline, row_names or data.channel_names, **params)

        build.names = tuple(data.channel_names)  # type: ignore[attr-defined]
        started = time.perf_counter()
        run_wise = _pooled(build, X, y, runs, run_folds, select=args.select)
        robot_wise = _pooled(build, X, y, runs, robot_fold, select=args.select)
        seconds = time.perf_counter() - started
        gap = 100 * (run_wise[0] - robot_wise[0])
        print(f"{pipeline}: run-wise {run_wise[0]:.3f} (folds {run_wise[1]}), leave-one-robot-"
              f"out {robot_wise[0]:.3f} (robots {robot_wise[1]}), gap {gap:.1f} points, "
              f"{seconds:.0f} s, load {os.getloadavg()[0]:.1f}; chosen {robot_wise[2]}",
              flush=True)  # fmt: skip
        rows.append((pipeline, run_wise[0], robot_wise[0], gap, *robot_wise[1], seconds))
        result["pipelines"][pipeline] = {
            "params": params, "run_wise": run_wise, "leave_one_robot_out": robot_wise,
            "gap_points": gap, "seconds": seconds,
        }  # fmt: skip
    print_table(
        f"Leave-one-robot-out vs run-wise, SYNTHETIC hexapods ({args.runs} x "
        f"{args.duration:g} s per robot, select {args.select}, channels "
        f"{args.channels or 'all'})",
        ["pipeline", "run-wise", "LORO", "gap pts", *[f"test {r}" for r in ROBOTS], "s"],
        rows,
    )
    write_json("leave_one_robot_out", result)


if __name__ == "__main__":
    main()
