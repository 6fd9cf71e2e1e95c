"""`train --calibrate/--smooth`, their report sections and `predict`'s calibrated
confidences, on SYNTHETIC BorealTC-layout runs: three asphalt and three ice runs and a
MIXED run that goes asphalt -> ice -> asphalt, labelled per row like BorealTC's MIXED run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli
from csv_runs import _imu, _wheels, write_runs

from terrainlog.cli import main
from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.evaluation.confidence import ALPHAS, WEIGHTS
from terrainlog.jobs.report import compare, load_runs
from terrainlog.jobs.train import run_calibrator, train
from terrainlog.models.calibration import class_scores
from terrainlog.models.persist import load_run_model
from terrainlog.store import Store

FAST = ["--param", "n_estimators=20"]
MIXED = [("asphalt", 0.0, 12.0), ("ice", 12.0, 24.0), ("asphalt", 24.0, 36.0)]


def _write_mixed(root: Path, seed: int = 7) -> None:
    rng = np.random.default_rng(seed)
    imu, wheels = [], []
    for terrain, start, end in MIXED:
        imu.append(_imu(terrain, start, end, rng))
        part = _wheels(terrain, end - start, rng)
        part["time"] += start
        part["terrain"] = terrain.upper()
        wheels.append(part)
    folder = root / "MIXED"
    folder.mkdir(parents=True)
    pd.concat(imu).to_csv(folder / "imu_06.csv", index=False)
    pd.concat(wheels).to_csv(folder / "pro_06.csv", index=False)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    out = tmp_path_factory.mktemp("calibrate-smooth")
    source = write_runs(out / "src", [("asphalt", 0.0)] * 3 + [("ice", 0.0)] * 3)
    _write_mixed(source)
    root = out / "store"
    assert ingest_cli(str(source), "--profile", "husky-borealtc", "--store", str(root)) == 0
    store = Store.open(root)
    spec = DatasetSpec(kind="window", folds=3, channels=("imu",), filters=("purity>=0.99",))
    create_dataset(store, "w", spec)
    create_dataset(store, "w2", DatasetSpec(kind="window", folds=2, channels=("imu",)))
    return store


def _row(store: Store, run_id: str) -> dict[str, object]:
    return next(r for r in store.runs.read().to_pylist() if r["run_id"] == run_id)


def test_train_calibrates_and_smooths_on_inner_folds_and_reports_it(
    store: Store, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--dataset", "w@1", "--pipeline", "alof-adaboost", *FAST]
    argv += ["--calibrate", "temperature", "--smooth", "hmm", "--store", str(store.root)]
    assert main(argv) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "; calibrated (temperature): ECE " in line and "; smoothed (hmm): accuracy" in line
    run_id = line.split()[1].rstrip(":")
    metrics = json.loads(str(_row(store, run_id)["metrics"]))

    calibration = metrics["calibration"]
    assert calibration["method"] == "temperature" and calibration["bins"] == 10
    assert [f["fold"] for f in calibration["folds"]] == [0, 1, 2]
    # each outer fold's calibrator saw only its training part's inner predictions
    dataset = load_dataset(store, "w@1")
    for entry in calibration["folds"]:
        assert entry["inner_segments"] == int((dataset.folds != entry["fold"]).sum())
    assert calibration["final"]["segments"] == len(dataset.y)

    smoothing = metrics["smoothing"]
    assert smoothing["mode"] == "hmm" and len(smoothing["fold_alpha"]) == 3
    assert set(smoothing["fold_alpha"]) <= set(ALPHAS)
    assert set(smoothing["fold_weight"]) <= set(WEIGHTS)
    assert set(calibration["ece_other"]) == {"isotonic"}
    assert 0.5 < smoothing["final"]["stay_probability"] < 1.0
    assert "online" in smoothing
    changes = [(s["log"], s["from"], s["to"]) for s in smoothing["switches"]]
    assert changes == [("MIXED/06", "asphalt", "ice"), ("MIXED/06", "ice", "asphalt")]
    for s in smoothing["switches"]:
        for key in ("delay_raw", "delay_online", "delay_smoothed"):
            assert s[key] is None or 0 <= s[key] < s["length"]

    (run,) = load_runs(store, [run_id])
    assert run.smoothed is not None
    assert run.smoothed.accuracy == pytest.approx(smoothing["accuracy"])
    assert run.ece_calibrated == pytest.approx(calibration["ece_after"])
    assert run.ece == pytest.approx(calibration["ece_before"])
    table = compare([run])
    assert "smoothed" in table.splitlines()[1] and "ECE" in table.splitlines()[1]

    assert main(["evaluate", run_id, "--json", "--store", str(store.root)]) == 0
    (shown,) = json.loads(capsys.readouterr().out)["runs"]
    assert shown["smoothed_accuracy"] == pytest.approx(smoothing["accuracy"])
    assert shown["ece_calibrated"] == pytest.approx(calibration["ece_after"])

    out = tmp_path / "report"
    assert main(["report", run_id, "--out", str(out), "--store", str(store.root)]) == 0
    md = (out / "report.md").read_text()
    assert "expected calibration error over 10 equal-width bins" in md
    assert "raw " in md and "calibrated " in md and "0.9-1.0" in md
    assert f"accuracy {smoothing['accuracy_before']:.3f} -> {smoothing['accuracy']:.3f}" in md
    assert "MIXED/06" in md and "asphalt -> ice" in md
    assert 'class="reliability"' in (out / "report.html").read_text()


def test_predict_writes_the_calibrated_confidence(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    result = train(
        store,
        "w@1",
        "alof-adaboost",
        {"n_estimators": "20"},
        calibrate="isotonic",
        smooth="hmm-online",
    )
    assert result.calibration is not None and result.smoothing is not None
    assert result.smoothing["mode"] == "hmm-online" and "online" not in result.smoothing
    assert all("delay_online" not in s for s in result.smoothing["switches"])
    row = _row(store, result.run_id)
    calibrator = run_calibrator(row)
    assert calibrator is not None and calibrator.method == "isotonic"
    argv = ["predict", "--run", result.run_id, "--store", str(store.root)]
    assert main(argv) == 0
    capsys.readouterr()
    events = store.labels.read().to_pandas()
    mine = events[events.origin == f"model:{result.run_id}"].set_index("segment_id")
    assert "calibrated (isotonic" in mine.note.iloc[0]

    dataset = load_dataset(store, "w@1")
    model = load_run_model(store, row)
    codes, log_scores = class_scores(model, dataset.X, len(dataset.classes))
    expected = calibrator.confidence(log_scores, codes)
    raw = model.predict_confidence(dataset.X)[1]
    ids = dataset.segments.column("segment_id").to_pylist()
    got = mine.loc[ids]
    assert np.allclose(got.confidence.to_numpy(), expected)
    assert list(got.label) == [dataset.classes[c] for c in codes]
    assert not np.allclose(expected, raw)  # the raw ones are something else


def test_an_uncalibrated_run_still_reports_its_ece(store: Store, tmp_path: Path) -> None:
    result = train(store, "w@1", "alof-adaboost", {"n_estimators": "20"})
    (run,) = load_runs(store, [result.run_id])
    assert run.ece is not None and run.ece_calibrated is None
    head = compare([run]).splitlines()[1]
    assert "smoothed" not in head and "ECE" not in head  # only runs calibrated have them
    assert run_calibrator(_row(store, result.run_id)) is None
    assert main(["report", result.run_id, "--out", str(tmp_path), "--store", str(store.root)]) == 0
    md = (tmp_path / "report.md").read_text()
    assert "confidences: raw " in md and "Smoothing" not in md


def test_options_that_cannot_run_are_refused(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    root = str(store.root)
    before = store.runs.read().num_rows
    argv = ["train", "--dataset", "w2@1", "--pipeline", "alof-adaboost", *FAST, "--store", root]
    assert main([*argv, "--smooth", "hmm-online"]) == 1
    assert "has 2 folds: --calibrate and --smooth choose on inner folds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*argv, "--calibrate", "platt"])
    assert "invalid choice: 'platt'" in capsys.readouterr().err
    assert store.runs.read().num_rows == before
