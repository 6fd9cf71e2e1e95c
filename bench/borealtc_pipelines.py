"""Every registered pipeline on the real BorealTC set, run-wise 5-fold, all in one run.

Ingests ../shared/data/borealtc (or uses --store), records dataset versions of 2.56 s windows
(IMU alone; IMU with the wheels' current and speed resampled onto the IMU clock; and the IMU
windows split window-wise, only to show why splits are by run), trains pipelines with
`terrainlog.jobs.train`, and prints accuracy, macro-F1 (pooled over out-of-fold predictions),
per-class recall and fit time. Run-wise folds group by run, so no run is on both sides.
Nothing is asserted.

By default the seed pipelines and aeon's baselines run on the IMU windows; the fast ones,
MiniRocket and rocket-fusion (terrainlog's own, tuned on inner folds of the training runs) on
IMU+wheels; MiniRocket window-wise; n_jobs=2 where a pipeline has it. That stays within 30
minutes on 2 cores; --full runs every pipeline on every set.

    python bench/borealtc_pipelines.py [--store DIR] [--pipelines minirocket,alof-adaboost] [--full]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, run_ingest, write_json

# name: (channels, split, pipelines run by default; None: all)
SETS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "imu": (
        "imu",
        "run",
        (
            "sherpatt-svm",
            "alof-adaboost",
            "sailr-svm-puk",
            "minirocket",
            "multirocket-hydra",
            "quant",
        ),
    ),
    "imu+wheels": (
        "imu,wheels",
        "run",
        ("sherpatt-svm", "alof-adaboost", "minirocket", "rocket-fusion"),
    ),
    "imu, window-wise": ("imu", "segment", ("minirocket",)),
}
PARALLEL = {"n_jobs": "2"}


def main() -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.errors import TerrainlogError
    from terrainlog.jobs.train import train
    from terrainlog.models.registry import pipeline_names, pipeline_params
    from terrainlog.store import Store

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--pipelines", help="comma-separated (default: see above)")
    parser.add_argument("--full", action="store_true", help="every pipeline on every set")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="terrainlog-pipebench-") as scratch:
        root = args.store or Path(scratch) / "store"
        if args.store is None:
            run_ingest([args.borealtc], "husky-borealtc", root, jobs=2)
        store = Store.open(root)
        rows, result = [], {"machine": machine(), "runs": []}
        bench_started = time.perf_counter()
        for set_name, (channels, split, default) in SETS.items():
            name = "bench-boreal-" + "".join(c if c.isalnum() else "-" for c in set_name)
            spec = DatasetSpec(
                kind="window",
                filters=("channels has imu",),
                split_by=split,
                folds=5,
                channels=tuple(channels.split(",")),
            )
            create_dataset(store, name, spec)
            if args.pipelines:
                names = args.pipelines.split(",")
            else:
                names = pipeline_names() if args.full else list(default)
            for pipeline in names:
                started = time.perf_counter()
                params = PARALLEL if "n_jobs" in pipeline_params(pipeline) else {}
                try:
                    run = train(store, f"{name}", pipeline, dict(params))
                except TerrainlogError as exc:
                    print(f"{set_name} {pipeline}: skipped: {exc}", flush=True)
                    continue
                print(f"{set_name} {pipeline}: accuracy {run.metrics.accuracy:.3f}", flush=True)
                recall = ", ".join(f"{c.label} {c.recall:.2f}" for c in run.metrics.per_class)
                rows.append(
                    (
                        set_name,
                        pipeline,
                        run.metrics.accuracy,
                        run.metrics.macro_f1,
                        run.fit_seconds,
                        time.perf_counter() - started,
                        recall,
                    )
                )
                result["runs"].append(_record(set_name, pipeline, run))
        print_table(
            "BorealTC, 2.56 s windows, run-wise 5 folds (pooled out-of-fold predictions)",
            [
                "channels",
                "pipeline",
                "accuracy",
                "macro-F1",
                "fit s",
                "total s",
                "recall per class",
            ],
            rows,
        )
        total = time.perf_counter() - bench_started
        print(f"\nwhole bench after ingest: {total:.0f} s")
        result["total_seconds"] = total
        write_json("borealtc_pipelines", result)


def _record(set_name: str, pipeline: str, run: Any) -> dict[str, Any]:
    return {
        "channels": set_name,
        "pipeline": pipeline,
        "run_id": run.run_id,
        "dataset": run.dataset,
        "accuracy": run.metrics.accuracy,
        "macro_f1": run.metrics.macro_f1,
        "fit_seconds": run.fit_seconds,
        "recall": {c.label: c.recall for c in run.metrics.per_class},
    }


if __name__ == "__main__":
    main()
