"""The learned seeds on SYNTHETIC hexapod logs: the contrastive attribute extractor and its
ablations (seed 000), and the SAIL-R CNN variants beside the SAIL-R SVM (seed 001).

Simulates two hexapod logs with `terrainlog.simulate` (different seeds: one to fit on, one
to test on, so no log is on both sides), ingests them with the builtin profile
`sim-hexapod` and cuts their contact segments, then:

- Contrastive (seed 000): accelerometer-sign contacts (`rule: accel_sign`, Savitzky-Golay
  smoothing) of each leg's accelerometer (x, z), resampled to 69 samples; every registered
  contrastive variant is fitted on the first log's stances and scored on the second's:
  KNN accuracy, silhouette of the reduced space by terrain, Hungarian-matched RMSE of the
  GMM's estimated attribute against the simulator's softness (both on [0, 1] scales), and
  Pearson r of estimate against softness over the terrains.
- SAIL-R (seed 001): force-threshold stances of each foot's taxels, shear and femur joint,
  resampled to 69 samples; sailr-svm-puk and sailr-cnn (raw, all, control): terrain
  accuracy and class accuracy (the CNN's class head; for the SVM its terrain predictions
  mapped to their class).

Labels are the terrain the simulator put under the foot at the middle of the stance.
Nothing is asserted. `--fast` makes shorter logs and fewer encoder iterations; `--part`
makes one of the two tables (two processes make both at once on two cores).

`--part registered` is issue 26's hexapod version instead: four 60 s logs (seeds 1-4) on
asphalt, sand, ice and grass ingested into one store, `dataset create --segments contact
--filter param.rule==force_threshold --length 69 --folds 4` (every channel: 195 rows,
labelled from the simulator's terrain under the body), and `terrainlog train` (the jobs'
`train`, run-wise pooled out of fold) of each of `--pipelines` (default: every registered
one, `sailr-svm-puk` first), printing its accuracy and its ratio to sailr-svm-puk's as each
finishes; the goal is no pipeline below 0.9. `--select forward` trains each with
`--select-channels forward` too (`--select-folds`), `--param PIPELINE:KEY=VALUE` passes a
parameter to one pipeline (repeatable), `--store` keeps the store (reused when present).

    python bench/hexapod_learned.py [--duration 240] [--fast] [--part contrastive|sailr|both]
    python bench/hexapod_learned.py --part registered [--pipelines a,b] [--select forward]
        [--select-folds 3] [--param sailr-cnn:lr=1e-3] [--store DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from _common import machine, print_table, write_json

LENGTH = 69
JOINT = "femur"


def _accel_fields(leg: str) -> dict[str, list[str]]:
    return {"leg_accel": [f"{leg}.x", f"{leg}.z"]}


def _step_fields(leg: str) -> dict[str, list[str]]:
    return {
        "taxels": [f"{leg}.normal_{i}" for i in range(6)] + [f"{leg}.shear"],
        "joints": [f"{leg}_{JOINT}.velocity", f"{leg}_{JOINT}.current"],
    }


def _names(fields: dict[str, list[str]]) -> tuple[str, ...]:
    return tuple(
        f"{channel}/{field.replace('lf', 'foot', 1)}"
        for channel, entries in fields.items()
        for field in entries
    )


def _log(tmp: Path, seed: int, duration_s: float) -> tuple[Any, Any]:
    from terrainlog.cli import main
    from terrainlog.simulate import simulate
    from terrainlog.store import Store

    log = simulate(tmp / f"sim{seed}", duration_s=duration_s, seed=seed)
    store = tmp / f"store{seed}"
    args = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(store)]
    assert main([*args, "--no-progress", "--jobs", "1"]) == 0
    return log, Store.open(store)


def _stances(log: Any, store: Any, rule: str, fields: Any) -> tuple[npt.NDArray[Any], ...]:
    import pyarrow.parquet as pq

    from terrainlog.segment.reader import SegmentReader

    truth = pq.read_table(log.stances).to_pandas().sort_values("start_index")
    starts = {leg: g.start_index.to_numpy() for leg, g in truth.groupby("leg")}
    terrains = {leg: g.terrain.astype(str).tolist() for leg, g in truth.groupby("leg")}
    reader = SegmentReader(store)
    rows = [
        r
        for r in store.segments_table().to_pylist()
        if r["kind"] == "contact" and f'"{rule}"' in r["params"] and r["member"] in starts
    ]
    xs, ys = [], []
    for row in rows:
        leg = row["member"]
        segment = reader.read(row, fields(leg), resample_to=LENGTH)
        middle = row["start_index"] + row["sample_count"] // 2
        k = int(np.searchsorted(starts[leg], middle, "right")) - 1
        xs.append(segment.values)
        ys.append(terrains[leg][max(k, 0)])
    x = np.stack(xs)
    keep = np.isfinite(x).all(axis=(1, 2))
    return x[keep], np.asarray(ys)[keep]


def _contrastive(
    train: Any, test: Any, fast: bool, variants: list[str] | None = None
) -> list[tuple[Any, ...]]:
    from terrainlog.models.contrastive import attribute_metrics
    from terrainlog.models.registry import CONTRASTIVE_VARIANTS, make_pipeline
    from terrainlog.simulate.terrains import TERRAINS

    softness = {name: t.softness for name, t in TERRAINS.items()}
    names = _names(_accel_fields("lf"))
    params = {"n_iters": "60", "depth": "6"} if fast else {}
    rows = []
    for variant in variants or list(CONTRASTIVE_VARIANTS):
        started = time.perf_counter()
        model = make_pipeline(variant, names, **params).fit(*train)
        m = attribute_metrics(model, test[0], test[1], softness)
        seconds = time.perf_counter() - started
        print(f"{variant}: KNN {m.knn_accuracy:.3f}, silhouette {m.silhouette:.3f}, RMSE "
              f"{m.hungarian_rmse:.3f}, Pearson r {m.pearson_r:.3f} ({m.dimension}) in "
              f"{seconds:.0f} s; load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
        rows.append((variant, m.knn_accuracy, m.silhouette, m.hungarian_rmse, m.pearson_r,
                     m.dimension, seconds))  # fmt: skip
    return rows


def _sailr(train: Any, test: Any) -> list[tuple[Any, ...]]:
    from terrainlog.labels.taxonomy import builtin_taxonomy
    from terrainlog.models.registry import make_pipeline

    taxonomy = builtin_taxonomy()
    names = _names(_step_fields("lf"))
    truth_class = np.asarray([taxonomy.class_of(t) for t in test[1]])
    common = {"drive_joint": f"_{JOINT}", "rate_hz": "200"}
    rows = []
    for pipeline in ("sailr-svm-puk", "sailr-cnn", "sailr-cnn-all", "sailr-cnn-control"):
        started = time.perf_counter()
        params = dict(common) if pipeline == "sailr-svm-puk" else {**common, "lr": "1e-3"}
        model = make_pipeline(pipeline, names, **params).fit(*train)
        predicted = model.predict(test[0])
        if hasattr(model, "predict_class"):
            classes, how = model.predict_class(test[0]), "class head"
        else:
            classes = np.asarray([taxonomy.class_of(t) for t in predicted])
            how = "terrain mapped"
        seconds = time.perf_counter() - started
        terrain_acc = float((predicted == test[1]).mean())
        class_acc = float((classes == truth_class).mean())
        print(f"{pipeline}: terrain {terrain_acc:.3f} class {class_acc:.3f} in {seconds:.0f} s; "
              f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
        rows.append((pipeline, terrain_acc, class_acc, how, seconds))
    return rows


def _hexapod_version(root: Path) -> Any:
    """Issue 26's hexapod version (see the module's doc) in the store at `root`, made once."""
    from terrainlog.cli import main as cli
    from terrainlog.simulate import simulate
    from terrainlog.store import Store

    store, made = root / "store", root / "hexapod-version.made"
    if not made.exists():
        for seed in (1, 2, 3, 4):
            log = simulate(
                root / "sims",
                duration_s=60.0,
                seed=seed,
                terrains=["asphalt", "sand", "ice", "grass"],
            )
            argv = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(store)]
            assert cli([*argv, "--no-progress", "--jobs", "1"]) == 0
        argv = ["dataset", "create", "--store", str(store), "--segments", "contact", "--filter"]
        argv += ["param.rule==force_threshold", "--length", "69", "--folds", "4", "hexapod"]
        assert cli([*argv, "--no-progress"]) == 0
        made.write_text("hexapod@1\n")
    return Store.open(store)


def _registered(args: argparse.Namespace) -> dict[str, Any]:
    from terrainlog.jobs.train import train
    from terrainlog.models.registry import pipeline_names

    wanted = args.pipelines.split(",") if args.pipelines else pipeline_names()
    order = ["sailr-svm-puk", *[p for p in wanted if p != "sailr-svm-puk"]]
    extra: dict[str, dict[str, str]] = {}
    for entry in args.param:
        name, _, pair = entry.partition(":")
        key, _, value = pair.partition("=")
        extra.setdefault(name, {})[key] = value
    modes = ["none"] if args.select == "none" else ["none", args.select]
    out: dict[str, Any] = {"runs": []}
    with tempfile.TemporaryDirectory(prefix="terrainlog-hexapod-") as scratch:
        root = Path(args.store) if args.store else Path(scratch)
        store = _hexapod_version(root)
        baseline = None
        rows = []
        for pipeline in order:
            for mode in modes if pipeline != "sailr-svm-puk" else ["none"]:
                started = time.perf_counter()
                try:
                    result = train(
                        store, "hexapod@1", pipeline, dict(extra.get(pipeline, {})),
                        select_channels=mode, select_folds=args.select_folds,
                    )  # fmt: skip
                except Exception as exc:  # a pipeline that cannot take these data: say so
                    print(f"{pipeline} (select {mode}): failed: {exc}", flush=True)
                    out["runs"].append({"pipeline": pipeline, "select": mode, "error": str(exc)})
                    continue
                seconds = time.perf_counter() - started
                accuracy = result.metrics.accuracy
                baseline = accuracy if pipeline == "sailr-svm-puk" else baseline
                ratio = accuracy / baseline if baseline else float("nan")
                groups = result.selection["final"]["groups"] if result.selection else None
                folds = [f.accuracy for f in result.fold_metrics]
                print(f"{pipeline} (select {mode}): accuracy {accuracy:.3f}, macro-F1 "
                      f"{result.metrics.macro_f1:.3f}, ratio {ratio:.3f}, folds "
                      f"{' '.join(f'{a:.3f}' for a in folds)}, groups {groups}, run "
                      f"{result.run_id}, {seconds:.0f} s, load {os.getloadavg()[0]:.1f}",
                      flush=True)  # fmt: skip
                rows.append((pipeline, mode, accuracy, result.metrics.macro_f1, ratio,
                             ",".join(groups or ["all"]), seconds))  # fmt: skip
                out["runs"].append({
                    "pipeline": pipeline, "select": mode, "params": extra.get(pipeline, {}),
                    "accuracy": accuracy, "macro_f1": result.metrics.macro_f1, "ratio": ratio,
                    "folds": folds, "selection": result.selection, "run_id": result.run_id,
                    "seconds": seconds,
                })  # fmt: skip
                write_json("hexapod_registered", out)
    print_table(
        "Registered pipelines on issue 26's hexapod version (run-wise, 4 folds, pooled)",
        ["pipeline", "select", "accuracy", "macro-F1", "/ svm-puk", "groups", "s"],
        rows,
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=240.0, help="seconds per log")
    parser.add_argument("--fast", action="store_true", help="120 s logs, short encoders")
    parser.add_argument(
        "--part",
        choices=["contrastive", "sailr", "both", "registered"],
        default="both",
        help="which table to make (two processes make both at once)",
    )
    parser.add_argument("--variants", help="comma-separated contrastive variants (default: all)")
    parser.add_argument("--pipelines", help="--part registered: these (default: all)")
    parser.add_argument("--select", choices=["none", "forward", "backward"], default="none")
    parser.add_argument("--select-folds", type=int, default=3)
    parser.add_argument("--param", action="append", default=[], metavar="PIPELINE:KEY=VALUE")
    parser.add_argument("--store", help="--part registered: keep (and reuse) the store here")
    args = parser.parse_args()
    if args.part == "registered":
        result = {"machine": machine(), "args": vars(args), **_registered(args)}
        write_json("hexapod_registered", result)
        return
    duration = 120.0 if args.fast else args.duration
    result: dict[str, Any] = {"machine": machine(), "duration_s": duration}
    with tempfile.TemporaryDirectory(prefix="terrainlog-hexapod-") as scratch:
        tmp = Path(scratch)
        fit_log, test_log = _log(tmp, 1, duration), _log(tmp, 2, duration)
        accel = [_stances(*log, "accel_sign", _accel_fields) for log in (fit_log, test_log)]
        steps = [_stances(*log, "force_threshold", _step_fields) for log in (fit_log, test_log)]
    print(f"accel-sign stances: fit {len(accel[0][1])}, test {len(accel[1][1])}; "
          f"force-threshold stances: fit {len(steps[0][1])}, test {len(steps[1][1])}")  # fmt: skip
    if args.part in {"contrastive", "both"}:
        chosen = args.variants.split(",") if args.variants else None
        contrastive = _contrastive(accel[0], accel[1], args.fast, chosen)
        print_table(
            "Contrastive attribute extractor and ablations, SYNTHETIC hexapod (fit log 1, "
            "test log 2)",
            ["variant", "KNN acc", "silhouette", "RMSE", "Pearson r", "estimate", "s"],
            contrastive,
        )
        result["contrastive"] = [list(r) for r in contrastive]
    if args.part in {"sailr", "both"}:
        sailr = _sailr(steps[0], steps[1])
        print_table(
            "SAIL-R on SYNTHETIC hexapod taxels (fit log 1, test log 2)",
            ["pipeline", "terrain acc", "class acc", "class from", "s"],
            sailr,
        )
        result["sailr"] = [list(r) for r in sailr]
    suffix = "" if args.part == "both" else f"_{args.part}"
    write_json(f"hexapod_learned{suffix}", result)


if __name__ == "__main__":
    main()
