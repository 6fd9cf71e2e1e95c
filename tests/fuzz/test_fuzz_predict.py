"""`terrainlog predict` meets a run's model file replaced by a special file (issue 24: a model
file symlinked to /dev/zero was read until memory ran out): a one-line error naming it, read
not at all, the labels table unchanged. The command runs under a memory limit and a time
limit, so a regression fails the test instead of the machine."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "jobs"))
from csv_runs import csv_store

from terrainlog.jobs.train import train
from terrainlog.labels.events import read_events
from terrainlog.store import Store

MEMORY_BYTES = 6 << 30


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Store, str, Path]:
    store = csv_store(tmp_path_factory.mktemp("predict-special"))
    result = train(store, "nosnow@1", "alof-adaboost", {"n_estimators": "5"})
    (run,) = [r for r in store.runs.read().to_pylist() if r["run_id"] == result.run_id]
    return store, result.run_id, store.objects.path_of(run["model_sha256"])


@pytest.mark.parametrize(
    ("target", "words"),
    [("/dev/zero", "resolves to /dev/zero, not a model file"), ("fifo", "not a regular file")],
)
def test_predict_refuses_a_model_file_that_is_a_special_file(
    trained: tuple[Store, str, Path], target: str, words: str
) -> None:
    store, run_id, model = trained
    kept = model.with_name(model.name + ".kept")
    model.replace(kept)
    try:
        if target == "fifo":
            os.mkfifo(model)
        else:
            model.symlink_to(target)
        before = read_events(store).num_rows
        try:
            done = subprocess.run(
                [sys.executable, "-m", "terrainlog", "predict", "--run", run_id],
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
                preexec_fn=_limited,
                env={**os.environ, "TERRAINLOG_STORE": str(store.root)},
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f"predict hung on a model file that is {target}")
        assert done.returncode == 1, done.stderr
        assert "Traceback" not in done.stderr and "MemoryError" not in done.stderr
        assert f"terrainlog: error: {model}: {words}" in done.stderr
        assert read_events(Store.open(store.root)).num_rows == before
    finally:
        model.unlink()
        kept.replace(model)
