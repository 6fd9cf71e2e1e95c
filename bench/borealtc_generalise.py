"""Per-log normalisation and augmentation on BorealTC run-wise (IMU + wheels, 2.56 s windows,
5 folds), each with and without the HMM smoother, and the option chosen on inner folds.
Nothing is asserted.

Each configuration is one `train(store, version, PIPELINE, params, smooth=...)` on the same
dataset version. With `--smooth hmm` the run's inner fits (each pair of outer folds left
out) give every outer fold's training part out-of-fold predictions, smoothed as the
smoother's own choice is made (`inner_right` of the run's smoothing record). The last line
chooses, for each outer fold, the configuration whose best inner smoothed accuracy is
highest (ties: the earlier configuration), and pools that configuration's smoothed
predictions of the fold: a figure in which no choice saw the outer test fold.

    python bench/borealtc_generalise.py --store DIR [--pipeline minirocket] [--smooth hmm] \\
        [--config ''] [--config per_log=centre] [--config per_log=standard] ...

A configuration is comma-separated KEY=VALUE pipeline parameters ('' for the defaults).
`--choose RUN,RUN,...` makes the same choice among runs already in the store (trained with
--smooth on the same dataset version, possibly by several invocations) and trains nothing.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, run_ingest


def _params(text: str) -> dict[str, str]:
    pairs = [p.split("=", 1) for p in text.split(",") if p.strip()]
    return {k.strip(): v.strip() for k, v in pairs}


def _choice(names: list[str], runs: list[dict[str, Any]]) -> str:
    """The line that chooses, per outer fold, the run with the most inner segments right
    after smoothing (ties: the earlier), and pools the chosen runs' smoothed folds."""
    inner, outer, sizes = [], [], []
    for run in runs:
        smoothing = run["smoothing"]
        fold_sizes = [sum(sum(r) for r in m["confusion"]) for m in run["fold_metrics"]]
        inner.append([max(r.values()) for r in smoothing["inner_right"]])
        outer.append([a * n for a, n in zip(smoothing["fold_accuracy"], fold_sizes, strict=True)])
        sizes = fold_sizes
    picks = [max(range(len(runs)), key=lambda c: (inner[c][f], -c)) for f in range(len(sizes))]
    right = sum(outer[c][f] for f, c in enumerate(picks))
    chosen = [names[c] for c in picks]
    return (
        f"chosen on inner folds per outer fold: {json.dumps(chosen)}; pooled smoothed "
        f"accuracy {right / sum(sizes):.3f}"
    )


def _stored(store: Any, ids: list[str]) -> tuple[list[str], list[dict[str, Any]]]:
    rows = {r["run_id"]: r for r in store.runs.read().to_pylist()}
    names, runs = [], []
    for run_id in ids:
        row = rows[next(k for k in rows if k.startswith(run_id))]
        metrics = json.loads(row["metrics"])
        runs.append(
            {"smoothing": metrics["smoothing"], "fold_metrics": json.loads(row["fold_metrics"])}
        )
        names.append(f"{row['pipeline']} {row['params']}")
    return names, runs


def main() -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.jobs.train import train
    from terrainlog.store import Store

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--pipeline", default="minirocket")
    parser.add_argument("--smooth", default="hmm", choices=("none", "hmm", "hmm-online"))
    parser.add_argument("--config", action="append", default=None)
    parser.add_argument("--dataset", default="", help="an existing version (default: made)")
    parser.add_argument("--choose", default="", help="RUN,RUN,...: choose among these runs")
    args = parser.parse_args()
    if args.choose:
        print(_choice(*_stored(Store.open(args.store), args.choose.split(","))), flush=True)
        return
    configs = args.config or ["", "per_log=centre", "per_log=standard"]
    with tempfile.TemporaryDirectory(prefix="terrainlog-generalise-") as scratch:
        root = args.store or Path(scratch) / "store"
        if args.store is None:
            run_ingest([args.borealtc], "husky-borealtc", root, jobs=1)
        store = Store.open(root)
        name = args.dataset
        if not name:
            spec = DatasetSpec(
                kind="window",
                filters=("channels has imu",),
                split_by="run",
                folds=5,
                channels=("imu", "wheels"),
            )
            name = f"bench-generalise-{int(time.time())}"
            create_dataset(store, name, spec)
        names: list[str] = []
        runs: list[dict[str, Any]] = []
        for text in configs:
            started = time.perf_counter()
            run = train(store, name, args.pipeline, _params(text), smooth=args.smooth)
            folds = " ".join(f"{m.accuracy:.3f}" for m in run.fold_metrics)
            line = (
                f"{args.pipeline} [{text or 'defaults'}] run {run.run_id}: accuracy "
                f"{run.metrics.accuracy:.3f} (macro-F1 {run.metrics.macro_f1:.3f}; folds {folds})"
            )
            smoothing: dict[str, Any] | None = run.smoothing
            if smoothing is not None:
                line += (
                    f"; {args.smooth} {smoothing['accuracy']:.3f} (macro-F1 "
                    f"{smoothing['macro_f1']:.3f}; folds "
                    + " ".join(f"{a:.3f}" for a in smoothing["fold_accuracy"])
                    + ")"
                )
                if "online" in smoothing:
                    line += f"; online {smoothing['online']['accuracy']:.3f}"
                names.append(text or "defaults")
                confusions = [{"confusion": m.confusion} for m in run.fold_metrics]
                runs.append({"smoothing": smoothing, "fold_metrics": confusions})
            print(f"{line} ({time.perf_counter() - started:.0f} s)", flush=True)
        if len(runs) > 1:
            print(_choice(names, runs), flush=True)


if __name__ == "__main__":
    main()
