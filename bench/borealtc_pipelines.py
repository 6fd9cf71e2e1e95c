"""Every registered pipeline on the real BorealTC set, run-wise 5-fold, all in one run.

Ingests ../shared/data/borealtc (or uses --store), records a dataset version of 2.56 s windows
for each channel set (IMU alone; IMU with the wheels' current and speed resampled onto the
IMU clock), trains every pipeline whose channels the set has with `terrainlog.jobs.train`,
and prints accuracy, macro-F1 (pooled over out-of-fold predictions), per-class recall and fit
time. Folds group by run, so no run is on both sides. Nothing is asserted.

    python bench/borealtc_pipelines.py [--store DIR] [--pipelines minirocket,alof-adaboost]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, run_ingest, write_json

CHANNEL_SETS = {"imu": "imu", "imu+wheels": "imu,wheels"}


def main() -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.errors import TerrainlogError
    from terrainlog.jobs.train import train
    from terrainlog.models.registry import pipeline_names
    from terrainlog.store import Store

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--pipelines", help="comma-separated (default: every registered one)")
    args = parser.parse_args()
    names = args.pipelines.split(",") if args.pipelines else pipeline_names()

    with tempfile.TemporaryDirectory(prefix="terrainlog-pipebench-") as scratch:
        root = args.store or Path(scratch) / "store"
        if args.store is None:
            run_ingest([args.borealtc], "husky-borealtc", root, jobs=2)
        store = Store.open(root)
        rows, result = [], {"machine": machine(), "runs": []}
        for set_name, channels in CHANNEL_SETS.items():
            name = f"bench-boreal-{set_name.replace('+', '-')}"
            spec = DatasetSpec(
                kind="window",
                filters=("channels has imu",),
                split_by="run",
                folds=5,
                channels=tuple(channels.split(",")),
            )
            create_dataset(store, name, spec)
            for pipeline in names:
                started = time.perf_counter()
                try:
                    run = train(store, f"{name}", pipeline, {})
                except TerrainlogError as exc:
                    print(f"{set_name} {pipeline}: skipped: {exc}")
                    continue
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
