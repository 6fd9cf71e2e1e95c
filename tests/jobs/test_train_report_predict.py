"""Train, evaluate, report and predict through the CLI, on SYNTHETIC logs with known terrain.

Three simulated hexapod runs (the simulator's ground truth gives every contact segment its
terrain), labels imported from that truth, a run-wise dataset version, then the jobs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli

from terrainlog.cli import main
from terrainlog.simulate import load_truth, simulate
from terrainlog.store import Store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("jobs")
    root = out / "store"
    rows = []
    for seed in (1, 2, 3):
        log = simulate(
            out, duration_s=45.0, seed=seed, terrains=["asphalt", "sand", "ice"], patch_m=1.5
        )
        assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(root)) == 0
        truth = load_truth(log)
        times, terrains = truth.time_ns, np.asarray(truth.terrain)
        segments = Store.open(root).segments_table().to_pandas()
        mine = segments[
            (segments.kind == "window")
            & (segments.start_ns >= times[0])
            & (segments.end_ns <= times[-1])
        ]
        for seg in mine.itertuples():
            part = terrains[(times >= seg.start_ns) & (times <= seg.end_ns)]
            values, counts = np.unique(part, return_counts=True)
            if counts.max() == len(part):  # whole windows on one terrain only
                rows.append({"segment_id": seg.segment_id, "label": values[0]})
    csv = out / "truth.csv"
    pd.DataFrame(rows).drop_duplicates("segment_id").to_csv(csv, index=False)
    assert main(["labels", "import", str(csv), "--author", "simulator", "--store", str(root)]) == 0
    assert (
        main(
            [
                "dataset",
                "create",
                "sim-windows",
                "--segments",
                "window",
                "--split",
                "run",
                "--folds",
                "3",
                "--channels",
                "wrench,leg_accel",
                "--store",
                str(root),
            ]
        )
        == 0
    )
    return root


def test_train_evaluate_report_predict(
    store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert (
        main(
            [
                "train",
                "--dataset",
                "sim-windows@1",
                "--pipeline",
                "alof-adaboost",
                "--store",
                str(store),
                "--json",
            ]
        )
        == 0
    )
    run = json.loads(capsys.readouterr().out)
    assert run["accuracy"] > 0.6  # three terrains: chance is about 0.33
    runs = Store.open(store).runs.read().to_pylist()
    assert [r["run_id"] for r in runs] == [run["run_id"]]
    assert runs[0]["split"].startswith("3 folds grouped by run (3 groups")
    assert main(["evaluate", run["run_id"], "--store", str(store)]) == 0
    assert "alof-adaboost" in capsys.readouterr().out
    assert main(["report", run["run_id"], "--out", str(tmp_path / "r"), "--store", str(store)]) == 0
    html = (tmp_path / "r" / "report.html").read_text()
    assert "<svg" in html and "specificity" in html and "3 folds grouped by run" in html
    assert (
        "| class | support | precision | recall | specificity | F1 |"
        in (tmp_path / "r" / "report.md").read_text()
    )
    assert main(["predict", "--run", run["run_id"], "--store", str(store)]) == 0
    assert "segments labelled by run" in capsys.readouterr().out
    events = Store.open(store).labels.read().to_pandas()
    model = events[events.origin == f"model:{run['run_id']}"]
    assert len(model) > 0 and model.confidence.between(0, 1).all()
    assert main(["store", "verify", "--store", str(store)]) == 0


def test_bad_jobs_fail_before_any_work(store: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["train", "--dataset", "nope@1", "--pipeline", "alof-adaboost", "--store", str(store)])
        == 1
    )
    assert "no dataset named 'nope'" in capsys.readouterr().err
    assert (
        main(
            [
                "train",
                "--dataset",
                "sim-windows@1",
                "--pipeline",
                "sailr-svm-puk",
                "--store",
                str(store),
            ]
        )
        == 1
    )
    assert "taxels/{name}.normal_{i}" in capsys.readouterr().err  # what sailr-svm-puk needs
    assert (
        main(
            [
                "train",
                "--dataset",
                "sim-windows@1",
                "--pipeline",
                "alof-adaboost",
                "--param",
                "n_estimators=many",
                "--store",
                str(store),
            ]
        )
        == 1
    )
    assert "n_estimators" in capsys.readouterr().err
    assert (
        main(["train", "--dataset", "sim-windows@1", "--pipeline", "magic", "--store", str(store)])
        == 1
    )
    assert "unknown pipeline 'magic'" in capsys.readouterr().err
