"""The job commands on the CSV store of csv_runs: train --allow-untestable, the error that
names it, predict's note on invalid segments, evaluate across versions, pipelines --json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from csv_runs import csv_store

from terrainlog.cli import main
from terrainlog.models.registry import pipeline_names
from terrainlog.store import Store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return csv_store(tmp_path_factory.mktemp("csv-cli"))


def _train(store: Store, dataset: str, *extra: str) -> list[str]:
    return [
        "train",
        "--dataset",
        dataset,
        "--pipeline",
        "alof-adaboost",
        "--param",
        "n_estimators=20",
        "--store",
        str(store.root),
        *extra,
    ]


def test_train_refuses_then_scores_with_allow_untestable(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_train(store, "imu@1")) == 1
    err = capsys.readouterr().err
    assert "terrainlog: error: dataset imu@1: fold" in err and "Traceback" not in err
    assert "tests class snow (SNOW/06)" in err and "--allow-untestable" in err
    assert main(_train(store, "imu@1", "--allow-untestable", "--json")) == 0
    captured = capsys.readouterr()
    run = json.loads(captured.out)
    assert [u["label"] for u in run["untestable"]] == ["snow"]
    assert run["left_out_invalid"] == 3
    assert "untestable, not scored: fold" in captured.err
    assert "3 segments with invalid samples left out" in captured.err
    assert main(["evaluate", run["run_id"], "--store", str(store.root)]) == 0
    assert "untestable, not scored" in capsys.readouterr().out
    assert main(["predict", "--run", run["run_id"], "--store", str(store.root)]) == 0
    captured = capsys.readouterr()
    assert "3 segments with invalid samples left out" in captured.err
    labelled = int(captured.out.split()[0])
    events = store.labels.read().to_pandas()
    assert (events.origin == f"model:{run['run_id']}").sum() == labelled > 0


def test_evaluate_compares_versions_of_the_same_windows(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    ids = []
    for dataset in ("imu@1", "both@1", "nosnow@1"):
        extra = () if dataset == "nosnow@1" else ("--allow-untestable",)
        assert main(_train(store, dataset, *extra, "--json")) == 0
        ids.append(json.loads(capsys.readouterr().out)["run_id"])
    assert main(["evaluate", ids[0], ids[1], "--store", str(store.root)]) == 0
    assert "datasets imu@1, both@1" in capsys.readouterr().out
    assert main(["evaluate", ids[0], ids[2], "--store", str(store.root)]) == 1
    err = capsys.readouterr().err
    assert "cannot be compared: the versions hold different segments" in err
    assert "Traceback" not in err


def test_pipelines_json_lists_every_pipeline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pipelines", "--json"]) == 0
    raw = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [p["name"] for p in raw] == pipeline_names()
    assert all(p["confidence"] and all(q["doc"] for q in p["params"]) for p in raw)


def test_a_truncated_model_is_named_by_predict(
    store: Store, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_train(store, "nosnow@1", "--json")) == 0
    run = json.loads(capsys.readouterr().out)
    row = next(r for r in store.runs.read().to_pylist() if r["run_id"] == run["run_id"])
    path = store.objects.path_of(row["model_sha256"])
    whole, mode = path.read_bytes(), path.stat().st_mode
    try:
        path.chmod(0o644)
        path.write_bytes(whole[:100])
        assert main(["predict", "--run", run["run_id"], "--store", str(store.root)]) == 1
    finally:
        path.write_bytes(whole)
        path.chmod(mode)
    err = capsys.readouterr().err
    assert str(path) in err and "refusing to load it" in err and "Traceback" not in err
