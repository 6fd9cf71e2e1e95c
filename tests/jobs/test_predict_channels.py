"""predict by default labels the logs that have the model's channels and says how many it left
out; a named log without them is an error; `segment_ids` limits it to those segments."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import SAMPLE, ingest_cli
from csv_runs import csv_store

from terrainlog.errors import TerrainlogError
from terrainlog.jobs.predict import predict, predict_segments
from terrainlog.jobs.train import train
from terrainlog.labels.events import read_events
from terrainlog.store import Store


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Store, str, str]:
    """The synthetic IMU + wheels runs and BorealTC's MIXED run (wheels only), and a run of
    an IMU model on the IMU runs' windows."""
    store = csv_store(tmp_path_factory.mktemp("predict-channels"))
    assert (
        ingest_cli(str(SAMPLE / "MIXED"), "--profile", "husky-borealtc", "--store", str(store.root))
        == 0
    )
    mixed = next(r["log_id"] for r in store.logs_table().to_pylist() if r["name"] == "MIXED/00")
    result = train(store, "nosnow@1", "alof-adaboost", {"n_estimators": "10"})
    return store, result.run_id, mixed


def _model_events(store: Store, run_id: str) -> list[dict[str, object]]:
    return [e for e in read_events(store).to_pylist() if e["origin"] == f"model:{run_id}"]


def test_every_log_means_every_log_with_the_models_channels(
    trained: tuple[Store, str, str],
) -> None:
    store, run_id, mixed = trained
    said: list[str] = []
    labelled = predict(store, run_id, progress=said.append)
    assert labelled > 0
    assert "1 logs without the model's channels left out" in said
    windows = {r["segment_id"]: r["log_id"] for r in store.segments_table().to_pylist()}
    logs = {windows[str(e["segment_id"])] for e in _model_events(store, run_id)}
    assert mixed not in logs and len(logs) >= 6


def test_a_named_log_without_the_channels_is_an_error(trained: tuple[Store, str, str]) -> None:
    store, run_id, mixed = trained
    with pytest.raises(TerrainlogError, match=r"MIXED/00 .* lacks the model's channels imu"):
        predict_segments(store, run_id, [mixed])


def test_segment_ids_limit_what_is_labelled(
    trained: tuple[Store, str, str], tmp_path: Path
) -> None:
    store, run_id, _mixed = trained
    before = {e["event_id"] for e in _model_events(store, run_id)}
    with_imu = {r["log_id"] for r in store.logs_table().to_pylist() if "imu" in r["channels"]}
    rows = [r for r in store.segments_table().to_pylist() if r["kind"] == "window"]
    chosen = set(sorted(str(r["segment_id"]) for r in rows if r["log_id"] in with_imu)[:2])
    done = predict_segments(store, run_id, segment_ids=chosen)
    assert done.labelled == 2
    new = [e for e in _model_events(store, run_id) if e["event_id"] not in before]
    assert {str(e["segment_id"]) for e in new} == chosen


def test_runs_lists_the_run_with_its_scores(
    trained: tuple[Store, str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.cli import main

    store, run_id, _mixed = trained
    assert main(["runs", "--store", str(store.root)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:4] == ["run", "created", "dataset", "pipeline"]
    (line,) = [row for row in out if row.startswith(run_id)]
    assert "nosnow@1" in line and "alof-adaboost" in line
    assert "local, 1 worker " in line  # the engine the folds ran on
    assert out[-1] == "1 run"
    assert main(["runs", "--store", str(store.root), "--pipeline", "minirocket"]) == 0
    assert (
        capsys.readouterr().out.strip()
        == "run  created  dataset  pipeline  accuracy  macro-F1  engine  split\n0 runs"
    )
    assert main(["runs", "--store", str(store.root), "--json"]) == 0
    (row,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert row["run_id"] == run_id and row["dataset"] == "nosnow@1"
    assert row["engine"] == {"name": "local", "address": "local", "workers": 1}
