"""minirocket on BorealTC run-wise (IMU + wheels, 2.56 s windows, 5 folds), the rows
standardised with the training segments' statistics (`standardise=true`, the default) and
as they come (`standardise=false`), on one dataset version in one run. Nothing is asserted.

    python bench/borealtc_standardise.py [--store DIR] [--pipeline minirocket]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import DEFAULT_BOREALTC, run_ingest


def main() -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.jobs.train import train
    from terrainlog.store import Store

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--pipeline", default="minirocket")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="terrainlog-standardise-") as scratch:
        root = args.store or Path(scratch) / "store"
        if args.store is None:
            run_ingest([args.borealtc], "husky-borealtc", root, jobs=1)
        store = Store.open(root)
        spec = DatasetSpec(
            kind="window",
            filters=("channels has imu",),
            split_by="run",
            folds=5,
            channels=("imu", "wheels"),
        )
        name = "bench-boreal-standardise"
        create_dataset(store, name, spec)
        for standardise in ("true", "false"):
            started = time.perf_counter()
            run = train(store, name, args.pipeline, {"standardise": standardise})
            folds = " ".join(f"{m.accuracy:.3f}" for m in run.fold_metrics)
            print(
                f"{args.pipeline} standardise={standardise}: accuracy {run.metrics.accuracy:.3f}"
                f", macro-F1 {run.metrics.macro_f1:.3f}, folds {folds} "
                f"({time.perf_counter() - started:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
