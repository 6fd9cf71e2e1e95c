"""Per-log normalisation (`--param per_log=centre|standard`, models/per_log.py): each log's
rows centred or standardised by that log's own segments, in train and in predict.

The invariance tests give one log's rows another gain and offset (a sensor with another
gain and bias, an IMU mounted so that gravity reads differently): a per-log standardised
model predicts that log exactly as before; the same model without the option does not.
The job test uses SYNTHETIC BorealTC-layout CSV runs (asphalt and ice, IMU + wheels).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli
from segment_data import CHANNELS, make_segments

from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.jobs.predict import predict
from terrainlog.jobs.train import train
from terrainlog.models.declare import GENERIC_PARAMS, PER_LOG, ParamError
from terrainlog.models.per_log import model_mode, normalise_logs
from terrainlog.models.persist import load_model, load_run_model, save_model
from terrainlog.models.registry import PIPELINES, make_config, make_pipeline
from terrainlog.store import Store


def _logs(n: int, per_log: int) -> np.ndarray[Any, Any]:
    return np.asarray([f"log{i // per_log}" for i in range(n)])


def test_each_log_is_centred_and_scaled_by_its_own_segments() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(12, 3, 20)) * [[[1.0], [5.0], [0.1]]] + [[[3.0], [-2.0], [40.0]]]
    logs = _logs(12, 4)
    X[logs == "log1"] = X[logs == "log1"] * 7.0 + 11.0
    centred = normalise_logs(X, logs, "centre")
    standard = normalise_logs(X, logs, "standard")
    for log in ("log0", "log1", "log2"):
        part = logs == log
        np.testing.assert_allclose(centred[part].mean(axis=(0, 2)), 0.0, atol=1e-12)
        np.testing.assert_allclose(centred[part].std(axis=(0, 2)), X[part].std(axis=(0, 2)))
        np.testing.assert_allclose(standard[part].mean(axis=(0, 2)), 0.0, atol=1e-12)
        np.testing.assert_allclose(standard[part].std(axis=(0, 2)), 1.0)
    assert normalise_logs(X, logs, "none") is X
    # a log's statistics are its own: the other logs do not move it
    np.testing.assert_allclose(normalise_logs(X[:4], logs[:4], "standard"), standard[:4])


def test_a_constant_row_keeps_scale_one_and_nan_tails_stay_nan() -> None:
    X = np.ones((4, 2, 10))
    X[:, 1] = np.arange(10.0)
    X[0, :, 7:] = np.nan  # a padded version's tail
    out = normalise_logs(X, ["a"] * 4, "standard")
    assert np.isnan(out[0, :, 7:]).all() and not np.isnan(out[1:]).any()
    np.testing.assert_allclose(out[1:, 0], 0.0)
    assert abs(np.nanmean(out[:, 1])) < 1e-12


def test_bad_mode_and_ids_are_refused() -> None:
    X = np.zeros((3, 1, 5))
    with pytest.raises(ValueError, match="per_log must be one of none, centre, standard"):
        normalise_logs(X, ["a"] * 3, "minmax")
    with pytest.raises(ValueError, match="3 segments but 2 log ids"):
        normalise_logs(X, ["a", "b"], "centre")


@pytest.mark.parametrize("name", list(PIPELINES))
def test_every_pipeline_takes_per_log_and_its_estimator_never_sees_it(name: str) -> None:
    assert make_config(name)[PER_LOG] == GENERIC_PARAMS[PER_LOG][1] == "none"
    assert make_config(name, {PER_LOG: "centre"})[PER_LOG] == "centre"
    with pytest.raises(ParamError, match=f"{name}: per_log must be one of none, centre"):
        make_config(name, {PER_LOG: "zscore"})
    if PIPELINES[name].requirement.any_of:  # channel needs: checked by make_pipeline
        return
    built = make_pipeline(name, ["imu/linear_acceleration.x"], per_log="standard")
    assert PER_LOG not in built.get_params()


def _gain_offset(X: np.ndarray[Any, Any], where: Any, rows: list[int]) -> np.ndarray[Any, Any]:
    out = X.copy()
    for row in rows:
        out[where, row] = out[where, row] * 1000.0 + 5.0
    return out


def test_a_per_log_model_ignores_one_logs_gain_and_offset(tmp_path: Path) -> None:
    name, params = "minirocket", {"n_kernels": 84}
    x, y, groups = make_segments(per_class=16, seed=0)
    x_test, _, test_groups = make_segments(per_class=16, seed=5)
    train_logs, test_logs = groups.astype(str), np.char.add("test", test_groups.astype(str))
    rows = [CHANNELS.index("imu/linear_acceleration.z"), CHANNELS.index("wheels/w.current")]
    one = test_logs == test_logs[0]
    shifted = _gain_offset(x_test, one, rows)

    model = make_pipeline(name, CHANNELS, **params)
    model.fit(normalise_logs(x, train_logs, "standard"), y, groups)
    model.per_log_ = "standard"
    path = tmp_path / "model.skops"
    loaded = load_model(path, save_model(model, path))
    assert model_mode(loaded) == "standard"  # saved with the model
    before = loaded.predict_confidence(normalise_logs(x_test, test_logs, "standard"))
    after = loaded.predict_confidence(normalise_logs(shifted, test_logs, "standard"))
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_allclose(before[1], after[1], rtol=1e-9, atol=1e-12)

    plain = make_pipeline(name, CHANNELS, **params).fit(x, y, groups)
    raw_before, raw_after = plain.predict_confidence(x_test), plain.predict_confidence(shifted)
    assert not np.allclose(raw_before[1][one], raw_after[1][one])  # the log moved without it


# ---- train and predict on a store ----------------------------------------------------------
TERRAINS = {"asphalt": (7.0, 0.4, 2.0), "ice": (17.0, 1.2, 4.0)}


def _write_run(folder: Path, number: int, terrain: str, seed: int, gain: float = 1.0) -> None:
    """A BorealTC-layout run (imu_NN.csv at 100 Hz, pro_NN.csv at 6.5 Hz); `gain` other
    than 1 scales the gyro and the motor currents and adds an offset (other sensors)."""
    rng = np.random.default_rng(seed)
    hz, amplitude, current = TERRAINS[terrain]
    t = np.arange(0.0, 16.0, 0.01)
    buzz = amplitude * np.sin(2 * np.pi * hz * t + rng.uniform(0, 2 * np.pi))
    noise = lambda: 0.05 * rng.standard_normal(len(t))  # noqa: E731
    imu = pd.DataFrame(
        {"time": t, "wx": noise(), "wy": 0.3 * buzz + noise(), "wz": noise(), "ax": noise(),
         "ay": 0.5 * buzz + noise(), "az": 9.81 + buzz + noise()}
    )  # fmt: skip
    if gain != 1.0:
        for column in ("wx", "wy", "wz"):
            imu[column] = imu[column] * gain + 0.2
    w = np.arange(0.0, 16.0, 1 / 6.5)
    wheels = pd.DataFrame(
        {"time": w, "curL": current + 0.3 * rng.standard_normal(len(w)),
         "curR": current + 0.3 * rng.standard_normal(len(w)),
         "velL": 0.5 + 0.02 * rng.standard_normal(len(w)),
         "velR": 0.5 + 0.02 * rng.standard_normal(len(w))}
    )  # fmt: skip
    if gain != 1.0:
        for column in ("curL", "curR"):
            wheels[column] = wheels[column] * gain + 2.0
    folder = folder / terrain.upper()
    folder.mkdir(parents=True, exist_ok=True)
    imu.to_csv(folder / f"imu_{number:02d}.csv", index=False)
    wheels.to_csv(folder / f"pro_{number:02d}.csv", index=False)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    out = tmp_path_factory.mktemp("per-log")
    for number, terrain in enumerate(["asphalt"] * 3 + ["ice"] * 3):
        _write_run(out / "src", number, terrain, seed=number)
    root = out / "store"
    assert ingest_cli(str(out / "src"), "--profile", "husky-borealtc", "--store", str(root)) == 0
    store = Store.open(root)
    create_dataset(store, "w", DatasetSpec(kind="window", folds=3, channels=("imu", "wheels")))
    # the first ice run again, its gyro and currents with another gain and offset: a new log
    _write_run(out / "src2", 3, "ice", seed=3, gain=3.0)
    assert ingest_cli(str(out / "src2"), "--profile", "husky-borealtc", "--store", str(root)) == 0
    return store


def _predicted(store: Store, run_id: str, log_id: str) -> pd.DataFrame:
    labels = store.labels.read().to_pandas()
    mine = labels[labels.origin == f"model:{run_id}"]
    segments = store.segments_table().to_pandas()
    mine = mine.merge(segments[["segment_id", "log_id", "start_index"]], on="segment_id")
    part = mine[mine.log_id == log_id].sort_values("start_index")
    return part[["start_index", "label", "confidence"]].reset_index(drop=True)


def test_train_normalises_each_log_and_predict_does_the_same(store: Store) -> None:
    dataset = load_dataset(store, "w@1")
    logs = store.logs_table().to_pandas()
    trained_on = set(dataset.segments["log_id"].to_pylist())
    twins = logs[logs.name == "ICE/03"]  # the run and its copy with other gains
    assert len(twins) == 2 and len(logs) == 7
    original_id = str(next(i for i in twins.log_id if i in trained_on))
    new_id = str(next(i for i in twins.log_id if i not in trained_on))
    run = train(store, "w@1", "alof-adaboost", {"n_estimators": "10", PER_LOG: "standard"})
    row = next(r for r in store.runs.read().to_pylist() if r["run_id"] == run.run_id)
    assert json.loads(row["params"])[PER_LOG] == "standard"
    assert model_mode(load_run_model(store, row)) == "standard"  # saved with the model
    assert predict(store, run.run_id, [original_id, new_id]) > 0
    seen, new = _predicted(store, run.run_id, original_id), _predicted(store, run.run_id, new_id)
    assert len(seen) == len(new) > 3
    pd.testing.assert_series_equal(seen.label, new.label)
    np.testing.assert_allclose(seen.confidence, new.confidence, rtol=1e-6)
