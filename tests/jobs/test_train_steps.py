"""Training on a dataset with step targets: every time step scored beside the segments.

The bundled BorealTC sample (MIXED/00 labels each wheel row) with 5 s windows of the wheels;
one run per terrain, so the folds leave classes untestable (`allow_untestable`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from step_store import step_store

from terrainlog.datasets import load_dataset
from terrainlog.jobs.report import compare, load_runs
from terrainlog.jobs.train import train
from terrainlog.models.registry import PIPELINES
from terrainlog.store import Store


@pytest.fixture(scope="module")
def ingested(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return step_store(tmp_path_factory.mktemp("train-steps") / "store")


@pytest.fixture
def store(ingested: Path, tmp_path: Path) -> Store:
    shutil.copytree(ingested, tmp_path / "store")
    return Store.open(tmp_path / "store")


def _predictions(store: Store, run_id: str) -> dict[str, list]:  # type: ignore[type-arg]
    row = next(r for r in store.runs.read().to_pylist() if r["run_id"] == run_id)
    path = store.object_path(row["predictions_sha256"], "predictions")
    return pq.read_table(path).to_pydict()


def test_a_segment_pipeline_gives_each_step_its_segment_prediction(store: Store) -> None:
    result = train(store, "steps@1", "minirocket", {"n_kernels": "84"}, allow_untestable=True)
    assert result.step_metrics is not None
    table = _predictions(store, result.run_id)
    for predicted, steps, true in zip(
        table["predicted"], table["steps_predicted"], table["steps_true"], strict=True
    ):
        assert set(steps) == {predicted} and len(steps) == len(true)
    scored = np.asarray(table["scored"])
    true = np.concatenate([np.asarray(t) for t in table["steps_true"]])
    predicted = np.concatenate([np.asarray(p) for p in table["steps_predicted"]])
    length = len(table["steps_true"][0])
    step_scored = np.repeat(scored, length)
    true, predicted = true[step_scored], predicted[step_scored]
    labelled = true >= 0
    assert labelled.sum() < true.size  # MIXED's blank rows are not scored
    expected = float(np.mean(true[labelled] == predicted[labelled]))
    assert result.step_metrics.accuracy == pytest.approx(expected)
    [run] = load_runs(store, [result.run_id])
    assert run.steps is not None and run.steps.accuracy == pytest.approx(expected)
    assert "step acc" in compare([run])


@pytest.mark.skipif(
    "puppy-rc" not in PIPELINES,
    reason="the registry does not merge terrainlog.models.puppy_registry.PUPPY_PIPELINES yet",
)
def test_a_per_step_pipeline_trains_and_scores_every_step(store: Store) -> None:
    params = {"n_nodes": "30"}
    result = train(store, "steps@1", "puppy-rc", params, allow_untestable=True, seed=3)
    assert result.step_metrics is not None and result.step_fold_metrics
    table = _predictions(store, result.run_id)
    assert any(len(set(steps)) > 1 for steps in table["steps_predicted"])  # per step
    again = train(store, "steps@1", "puppy-rc", params, allow_untestable=True, seed=3)
    assert again.step_metrics is not None
    assert again.step_metrics.accuracy == result.step_metrics.accuracy
    data = load_dataset(store, "steps@1")
    assert len(table["steps_true"][0]) == data.X.shape[2]
