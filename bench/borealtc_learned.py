"""The learned (torch) pipelines on BorealTC beside MiniRocket and MultiRocket-Hydra, one run.

Ingests ../shared/data/borealtc (or uses --store), records one dataset version of 2.56 s
windows of IMU + wheel current and speed (the set where MultiRocket-Hydra is best), split
by run into 5 folds, and trains every pipeline of the preset with `terrainlog.jobs.train`:
the same folds, pooled out-of-fold accuracy and macro-F1, the same final model. The torch
pipelines make every choice on inner splits of the training runs (early stopping); nothing
is tuned on the outer folds. Nothing is asserted.

Presets (on 2 shared cores):
- `fast`: spectral-cnn (one network, spectrum bins averaged in pairs) beside MiniRocket.
  Leaves out MultiRocket-Hydra (about 6 minutes on a quiet machine, and a minute of numba
  compiling), the spectral-cnn ensemble, resnet1d and sailr-cnn.
- `standard` (default): `fast` plus rocket-spectral (MiniRocket + ridge and one spectral
  network, fused by a weight chosen on held-out training runs) and MultiRocket-Hydra.
- `full`: `standard` plus a three-network spectral-cnn ensemble, resnet1d (time domain)
  and sailr-cnn (raw, windows resampled to 69 samples).

Besides the pooled figures, the accuracy of each outer fold is printed: spectral-cnn's
design (log spectra rather than the time-domain resnet1d) was picked after comparing the
two on outer fold 0 once, so folds 1-4 are the figures no choice has seen.

    python bench/borealtc_learned.py [--store DIR] [--preset fast|standard|full] [--only A,B]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, run_ingest, write_json

SPECTRAL = {"bin_pool": "2", "n_models": "1"}
RESNET = {"width": "16", "downsample": "2", "max_epochs": "30", "patience": "8"}
# (label, pipeline, params)
FAST: list[tuple[str, str, dict[str, str]]] = [
    ("minirocket", "minirocket", {"n_jobs": "2"}),
    ("spectral-cnn x1", "spectral-cnn", SPECTRAL),
]
STANDARD = [
    *FAST,
    ("rocket-spectral", "rocket-spectral", {}),
    ("multirocket-hydra", "multirocket-hydra", {"n_jobs": "2"}),
]
FULL = [
    *STANDARD,
    ("spectral-cnn x3", "spectral-cnn", {**SPECTRAL, "n_models": "3"}),
    ("resnet1d", "resnet1d", RESNET),
    ("sailr-cnn (raw)", "sailr-cnn", {"lr": "1e-3", "max_epochs": "60", "patience": "10"}),
]
PRESETS = {"fast": FAST, "standard": STANDARD, "full": FULL}


def main() -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.jobs.train import train
    from terrainlog.store import Store

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--store", type=Path, help="an existing store holding BorealTC")
    parser.add_argument("--preset", choices=list(PRESETS), default="standard")
    parser.add_argument("--only", help="comma-separated labels of the preset to run")
    args = parser.parse_args()
    chosen = PRESETS[args.preset]
    if args.only:
        chosen = [entry for entry in chosen if entry[0] in args.only.split(",")]

    with tempfile.TemporaryDirectory(prefix="terrainlog-learnedbench-") as scratch:
        root = args.store or Path(scratch) / "store"
        if args.store is None:
            run_ingest([args.borealtc], "husky-borealtc", root, jobs=2)
        store = Store.open(root)
        spec = DatasetSpec(
            kind="window",
            filters=("channels has imu",),
            split_by="run",
            folds=5,
            channels=("imu", "wheels"),
        )
        name = "bench-boreal-learned"
        create_dataset(store, name, spec)
        rows, result = [], {"machine": machine(), "preset": args.preset, "runs": []}
        started_all = time.perf_counter()
        result["dataset_sha256"] = _index_sha(store, name)
        for label, pipeline, params in chosen:
            started = time.perf_counter()
            run = train(store, name, pipeline, dict(params))
            total = time.perf_counter() - started
            print(f"{label}: accuracy {run.metrics.accuracy:.3f} in {total:.0f} s", flush=True)
            recall = ", ".join(f"{c.label} {c.recall:.2f}" for c in run.metrics.per_class)
            folds = " ".join(f"{m.accuracy:.3f}" for m in run.fold_metrics)
            row = (label, run.metrics.accuracy, run.metrics.macro_f1, folds, run.fit_seconds,
                   recall)  # fmt: skip
            rows.append(row)
            result["runs"].append(_record(label, pipeline, params, run, total))
        print_table(
            "BorealTC, 2.56 s windows of IMU + wheels, run-wise 5 folds (pooled out of fold)",
            ["pipeline", "accuracy", "macro-F1", "folds 0-4", "fit s", "recall per class"],
            rows,
        )
        result["total_seconds"] = time.perf_counter() - started_all
        print(f"\nwhole bench after ingest: {result['total_seconds']:.0f} s")
        write_json("borealtc_learned", result)


def _index_sha(store: Any, name: str) -> str:
    from terrainlog.datasets.load import load_index

    info, _index = load_index(store, name)
    print(f"dataset {info.ref}: index sha256 {info.index_sha256}", flush=True)
    return str(info.index_sha256)


def _record(
    label: str, pipeline: str, params: dict[str, str], run: Any, total: float
) -> dict[str, Any]:
    return {
        "label": label,
        "pipeline": pipeline,
        "params": params,
        "run_id": run.run_id,
        "accuracy": run.metrics.accuracy,
        "macro_f1": run.metrics.macro_f1,
        "fold_accuracy": [m.accuracy for m in run.fold_metrics],
        "fit_seconds": run.fit_seconds,
        "total_seconds": total,
        "recall": {c.label: c.recall for c in run.metrics.per_class},
    }


if __name__ == "__main__":
    main()
