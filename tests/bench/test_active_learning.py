"""bench/active_learning.py on a tiny real store: the bundled BorealTC sample, each run cut in
two halves (so every terrain has two runs and a run-wise split keeps each terrain on both
sides). The quick run's output has its structure and every order's curve grows in labels
given; the confidences the bench ranks by are the fitted pipeline's own."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "bench"
SAMPLE = REPO / "data" / "sample" / "borealtc"
ORDERS = ["least confident", "least confident, log by log", "disagrees with model", "random"]


def _halves(source: Path, target: Path, run: str, new_run: str) -> None:
    """Run `run`'s imu and pro files cut at the middle of its time span: the first half
    keeps the run's number, the second (its times from 0 again) is run `new_run`."""
    imu = (source / f"imu_{run}.csv").read_text().splitlines()
    end = float(imu[-1].split(",", 1)[0])
    for kind in ("imu", "pro"):
        header, *rows = (source / f"{kind}_{run}.csv").read_text().splitlines()
        times = [float(r.split(",", 1)[0]) for r in rows]
        first = [r for r, t in zip(rows, times, strict=True) if t < end / 2]
        later = [(t, r) for r, t in zip(rows, times, strict=True) if t >= end / 2]
        start = later[0][0]
        second = [f"{t - start!r}," + r.split(",", 1)[1] for t, r in later]
        (target / f"{kind}_{run}.csv").write_text("\n".join([header, *first]) + "\n")
        (target / f"{kind}_{new_run}.csv").write_text("\n".join([header, *second]) + "\n")


@pytest.fixture(scope="module")
def tiny_borealtc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tiny") / "borealtc"
    for terrain in sorted(p for p in SAMPLE.iterdir() if p.is_dir()):
        imus = sorted(terrain.glob("imu_*.csv"))
        if not imus:
            continue  # MIXED has no IMU file
        run = imus[0].stem.split("_", 1)[1]
        (root / terrain.name).mkdir(parents=True)
        _halves(terrain, root / terrain.name, run, f"{int(run) + 50:02d}")
    return root


def test_quick_run_writes_curves_that_grow_in_labels(tiny_borealtc: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    done = subprocess.run(
        [
            sys.executable,
            str(BENCH / "active_learning.py"),
            *("--borealtc", str(tiny_borealtc), "--quick", "--pipeline", "alof-adaboost"),
            *("--folds", "2", "--batch", "4", "--rounds", "3", "--seeds", "2"),
            *("--out", str(out), "--tmp", str(tmp_path)),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    result: dict[str, Any] = json.loads((out / "active_learning.json").read_text())
    assert list(result["orders"]) == ORDERS
    pool = result["split"]["pool_segments"]
    assert result["split"]["test_segments"] > 0 and pool > 0
    assert result["all_labels"]["labels"] == pool
    assert 0.0 <= result["all_labels"]["accuracy"] <= 1.0
    assert result["target"] == pytest.approx(0.95 * result["all_labels"]["accuracy"])
    for order, runs in result["orders"].items():
        assert [r["seed"] for r in runs["seeds"]] == [0, 1], order
        for run in runs["seeds"]:
            labels = [p["labels"] for p in run["curve"]]
            assert labels[0] == 4 and 2 <= len(labels) <= 4, (order, labels)
            assert all(b > a for a, b in itertools.pairwise(labels)), (order, labels)
            assert labels[-1] <= pool
            assert all(0.0 <= p["accuracy"] <= 1.0 for p in run["curve"])
            reach = run["labels_to_target"]
            assert reach is None or reach in labels
        mean = [p["labels"] for p in runs["mean_curve"]]
        assert mean == sorted(mean), (order, mean)
    # every order starts from the same seeded first batch
    firsts = {
        o: [r["curve"][0]["accuracy"] for r in v["seeds"]] for o, v in result["orders"].items()
    }
    assert firsts["least confident"] == firsts["random"] == firsts["disagrees with model"]
    assert set(result["labels_to_target"]) == set(ORDERS)
    assert (out / "active_learning.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (out / "active_learning.csv").read_text().splitlines()
    points = sum(len(r["curve"]) for v in result["orders"].values() for r in v["seeds"])
    assert lines[0] == "order,seed,round,labels,accuracy,macro_f1" and len(lines) == points + 1
    assert "labels to 95%, least confident" in done.stdout


@pytest.fixture(scope="module")
def bench_module() -> Any:
    sys.path.insert(0, str(BENCH))
    try:
        import active_learning
    finally:
        sys.path.remove(str(BENCH))
    return active_learning


@pytest.fixture(scope="module")
def tiny_store(
    bench_module: Any, tiny_borealtc: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    root = tmp_path_factory.mktemp("store") / "store"
    bench_module.build_store(tiny_borealtc, root)
    return root


@pytest.fixture(scope="module")
def tiny_split(bench_module: Any, tiny_store: Path) -> Any:
    from terrainlog.store import Store

    return bench_module.load_split(Store.open(tiny_store), ("imu", "wheels"), 2, 0)


@pytest.mark.parametrize("pipeline", ["alof-adaboost", "sherpatt-svm"])
def test_the_ranked_confidences_are_the_fitted_pipelines_own(
    bench_module: Any, tiny_split: Any, pipeline: str
) -> None:
    al, split = bench_module, tiny_split
    settings = al.pipeline_settings(pipeline, {}, split.rate_hz, quick=True)
    refit = al.HeadRefit(pipeline, split.channel_names, settings, split.pool_x, split.pool_y)
    rows = np.arange(0, len(split.pool_y), 2)  # half the pool labelled
    head, present = refit.fit(refit.pool_F[rows], split.pool_y[rows])
    codes, confidence = refit.predict_confidence(head, present, refit.pool_F)
    fitted = refit.as_pipeline(head, present, split.classes)
    labels, own = fitted.predict_confidence(split.pool_x)
    assert list(labels) == [split.classes[c] for c in codes]
    np.testing.assert_allclose(confidence, own, rtol=1e-12, atol=1e-12)
    assert confidence.min() < confidence.max()  # a ranking, not one value


def test_calibrate_ranks_by_calibrated_confidences(bench_module: Any, tiny_store: Path) -> None:
    pytest.importorskip("terrainlog.models.calibration")
    from terrainlog.store import Store

    # five folds: the pool (8 of the 10 runs) holds two runs of some terrains, so a run
    # left out of an inner fold can have its terrain scored
    al, store = bench_module, Store.open(tiny_store)
    split = al.load_split(store, ("imu", "wheels"), 5, 0)
    settings = al.pipeline_settings("alof-adaboost", {}, split.rate_hz, quick=True)
    refit = al.HeadRefit("alof-adaboost", split.channel_names, settings, split.pool_x, split.pool_y)
    rows = al.base_queue(store, split.pool_ids)
    runs = {}
    for calibrate in ("none", "temperature"):
        runs[calibrate], _ = al.simulate(
            order="least confident",
            seed=0,
            rows=rows,
            split=split,
            refit=refit,
            test_f=refit.transform(split.test_x),
            batch=12,
            rounds=2,
            calibrate=calibrate,
        )
    assert [p.get("calibrated") for p in runs["none"]] == [False, False, None]
    assert [p.get("calibrated") for p in runs["temperature"]] == [True, True, None]
    assert runs["none"][0] == {**runs["temperature"][0], "calibrated": False}


def test_first_sets_the_random_start_then_rounds_of_batch(
    bench_module: Any, tiny_store: Path, tiny_split: Any
) -> None:
    from terrainlog.store import Store

    al, split = bench_module, tiny_split
    settings = al.pipeline_settings("alof-adaboost", {}, split.rate_hz, quick=True)
    refit = al.HeadRefit("alof-adaboost", split.channel_names, settings, split.pool_x, split.pool_y)
    curve, _ = al.simulate(
        order="least confident",
        seed=1,
        rows=al.base_queue(Store.open(tiny_store), split.pool_ids),
        split=split,
        refit=refit,
        test_f=refit.transform(split.test_x),
        batch=3,
        rounds=2,
        first=8,
    )
    assert [p["labels"] for p in curve] == [8, 11, 14]
