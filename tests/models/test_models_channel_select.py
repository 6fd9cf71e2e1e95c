"""Channel-group selection on inner run-wise folds (`train --select-channels`).

The data are SYNTHETIC BorealTC-layout runs (three asphalt, three ice) in which the IMU
carries the terrain (a vibration of a terrain's own frequency) and the wheels are pure noise
(current and speed drawn alike on both terrains). The selection must keep the IMU and drop
the wheels, choose on the training part of each outer fold only, record what it chose and
show it in `report` and `models show`; the model it saves takes the dataset version's rows.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli

from terrainlog.cli import main
from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.jobs.train import FoldJob, fit_fold
from terrainlog.models.channel_select import (
    channel_groups,
    fit_selected,
    inner_folds,
    restrict,
    select_groups,
)
from terrainlog.models.persist import load_model, load_run_model, save_model
from terrainlog.models.registry import make_pipeline
from terrainlog.store import Store

FAST = {"n_kernels": 84}
VIBRATION_HZ = {"asphalt": 7.0, "ice": 17.0}


def _write_runs(root: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    for number, terrain in enumerate(["asphalt", "ice"] * 3):
        folder = root / terrain.upper()
        folder.mkdir(parents=True, exist_ok=True)
        t = np.arange(0.0, 16.0, 0.01)
        buzz = np.sin(2 * np.pi * VIBRATION_HZ[terrain] * t + rng.uniform(0, 6.3))
        noise = lambda n: 0.05 * rng.standard_normal(n)  # noqa: E731
        imu = {"time": t, "wx": noise(len(t)), "wy": 0.3 * buzz + noise(len(t))}
        imu |= {"wz": noise(len(t)), "ax": noise(len(t)), "ay": 0.5 * buzz + noise(len(t))}
        imu["az"] = 9.81 + buzz + noise(len(t))
        pd.DataFrame(imu).to_csv(folder / f"imu_{number:02d}.csv", index=False)
        w = np.arange(0.0, 16.0, 1 / 6.5)
        wheels = {"time": w}
        for key, level in (("curL", 3.0), ("curR", 3.0), ("velL", 0.5), ("velR", 0.5)):
            wheels[key] = level + 0.3 * rng.standard_normal(len(w))  # the same on both
        pd.DataFrame(wheels).to_csv(folder / f"pro_{number:02d}.csv", index=False)
    return root


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    out = tmp_path_factory.mktemp("channel-select")
    source = _write_runs(out / "src")
    root = out / "store"
    assert ingest_cli(str(source), "--profile", "husky-borealtc", "--store", str(root)) == 0
    store = Store.open(root)
    create_dataset(store, "both", DatasetSpec(kind="window", folds=3, channels=("imu", "wheels")))
    return store


def _row(store: Store, run_id: str) -> dict[str, Any]:
    return next(r for r in store.runs.read().to_pylist() if r["run_id"] == run_id)


def test_select_channels_drops_the_noise_group_records_and_shows_it(
    store: Store, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--dataset", "both@1", "--pipeline", "minirocket"]
    argv += ["--param", "n_kernels=84", "--select-channels", "forward"]
    assert main([*argv, "--store", str(store.root)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.endswith("; channel groups (forward): imu"), line
    run_id = line.split()[1].rstrip(":")
    row = _row(store, run_id)
    record = json.loads(row["metrics"])["channel_selection"]
    assert record["method"] == "forward" and record["inner_folds"] == 3
    assert record["final"]["groups"] == ["imu"] and record["final"]["dropped"] == ["wheels"]
    dataset = load_dataset(store, "both@1")
    runs = dataset.groups.astype(str)
    assert [f["fold"] for f in record["folds"]] == [0, 1, 2]
    for fold in record["folds"]:
        assert fold["groups"] == ["imu"]
        # the inner folds were made of the outer fold's training runs, none of its test runs
        assert set(fold["runs"]) == set(runs[dataset.folds != fold["fold"]].tolist())
        tried = {tuple(t["groups"]): t["accuracy"] for t in fold["tried"]}
        assert tried[("imu",)] > tried[("wheels",)]
    assert set(record["final"]["runs"]) == set(runs.tolist())

    # the saved model takes the version's rows (imu and wheels) and reads the IMU's
    model = load_run_model(store, row)
    assert all(n.startswith("imu/") for n in model.channel_names)
    assert model.input_channel_names_ == tuple(dataset.channel_names)
    assert (model.predict(dataset.X) == dataset.y).mean() > 0.9
    assert main(["predict", "--run", run_id, "--store", str(store.root)]) == 0

    assert main(["report", run_id, "--out", str(tmp_path), "--store", str(store.root)]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "Channel selection:" in report
    assert "final model imu (dropped wheels)" in report
    assert "fold 2: imu" in (tmp_path / "report.html").read_text()

    capsys.readouterr()
    assert (
        main(["models", "promote", "terrain", run_id, "--create", "--store", str(store.root)]) == 0
    )
    assert main(["models", "show", "terrain", "--store", str(store.root)]) == 0
    shown = capsys.readouterr().out
    assert f"run {run_id}: channel groups (forward selection on 3 run-wise inner" in shown
    assert "final model imu (dropped wheels)" in shown


def test_a_fold_s_choice_never_sees_its_test_fold(store: Store) -> None:
    dataset = load_dataset(store, "both@1")
    names = tuple(dataset.channel_names)

    def job(x: Any) -> FoldJob:
        return FoldJob(
            "minirocket", names, dict(FAST), 0, x, dataset.y, dataset.groups, dataset.folds,
            None, len(dataset.classes), select="forward",
        )  # fmt: skip

    first = fit_fold(0, job(dataset.X)).selection
    # the test fold's segments swapped for ones in which the wheels carry the terrain and
    # the IMU is noise: a choice that looked at them would change
    altered = dataset.X.copy()
    test = dataset.folds == 0
    rng = np.random.default_rng(5)
    rows = channel_groups(names)
    altered[np.ix_(test, rows["imu"])] = rng.normal(size=(test.sum(), len(rows["imu"]), 1))
    wheels = np.ix_(test, rows["wheels"])
    altered[wheels] = dataset.y[test][:, None, None] * 10.0 + rng.normal(size=altered[wheels].shape)
    second = fit_fold(0, job(altered)).selection
    assert first is not None and second is not None
    assert second == first
    assert not set(first["runs"]) & set(dataset.groups[test].astype(str).tolist())


def _arrays(seed: int) -> tuple[Any, ...]:
    """Two classes in six runs: imu rows carry the class (its frequency), gnss and odometry
    rows are noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(48) / 48
    xs, ys, runs = [], [], []
    for run in range(6):
        for label in (0, 1):
            for _ in range(8):
                phase = rng.uniform(0, 6.3)
                signal = np.sin(2 * np.pi * (3 + 5 * label) * t + phase)
                imu = signal[None] + 0.2 * rng.standard_normal((2, 48))
                xs.append(np.concatenate([imu, rng.standard_normal((3, 48))]))
                ys.append(["asphalt", "ice"][label])
                runs.append(f"run{run}")
    names = ("imu/angular_velocity.x", "imu/angular_velocity.y", "gnss/east", "gnss/north")
    names += ("odometry/position.x",)
    return np.stack(xs), np.asarray(ys), np.asarray(runs), names


def test_backward_elimination_drops_the_noise_groups_and_the_model_takes_every_row(
    tmp_path: Path,
) -> None:
    X, y, runs, names = _arrays(0)

    def build(rows: tuple[str, ...]) -> Any:
        return make_pipeline("minirocket", rows, **FAST)

    selection = select_groups(build, X, y, runs, names, method="backward", folds=3)
    assert selection.groups == ("imu",) and selection.dropped == ("gnss", "odometry")
    assert selection.tried[0].groups == ("imu", "gnss", "odometry")  # backward starts full
    forward = select_groups(build, X, y, runs, names, method="forward", folds=3)
    assert forward.groups == ("imu",)
    assert [s.groups for s in forward.tried[:3]] == [("imu",), ("gnss",), ("odometry",)]

    model, chosen = fit_selected(build, X, y, runs, names, method="forward", folds=3)
    assert chosen == forward
    X_test, y_test, _, _ = _arrays(1)
    predicted = model.predict(X_test)
    assert (predicted == y_test).mean() > 0.9
    # flattened X with every row, and the model saved and loaded, give the same predictions
    assert (model.predict(X_test.reshape(len(X_test), -1)) == predicted).all()
    sha = save_model(model, tmp_path / "m.skops")
    loaded = load_model(tmp_path / "m.skops", sha)
    assert loaded.input_channel_names_ == names
    assert (loaded.predict(X_test) == predicted).all()
    # refitting on the model's own rows forgets the wider input
    assert not hasattr(model.fit(X[:, :2], y), "input_channel_names_")


def test_a_group_the_pipelines_fit_refuses_is_passed_over_not_fatal() -> None:
    """AdaBoost refuses rows that are constant ("worse than random"): a forward selection
    over such a group and an informative one keeps the informative one."""
    X, y, runs, names = _arrays(2)
    X[:, 2:] = 1.0  # gnss and odometry: constant

    def build(rows: tuple[str, ...]) -> Any:
        return make_pipeline("alof-adaboost", rows, n_estimators=5)

    selection = select_groups(build, X, y, runs, names, method="forward", folds=3)
    assert selection.groups == ("imu",)
    tried = [s.groups for s in selection.tried]
    assert tried[0] == ("imu",) and ("gnss",) not in tried and ("odometry",) not in tried


def test_inner_folds_are_whole_runs_with_each_class_spread() -> None:
    y = np.asarray(["a"] * 4 + ["b"] * 4 + ["a"] * 2)
    runs = np.asarray(["r1", "r1", "r2", "r2", "r3", "r3", "r4", "r4", "r5", "r5"])
    folds = inner_folds(y, runs, 2, seed=3)
    for run in set(runs.tolist()):
        assert len(set(folds[runs == run].tolist())) == 1
    for label in ("a", "b"):  # two runs or more of a class: in both folds
        assert set(folds[y == label].tolist()) == {0, 1}
    with pytest.raises(ValueError, match="at least two runs"):
        inner_folds(y, np.asarray(["r1"] * len(y)), 3, seed=0)


def test_a_network_fitted_on_some_rows_saves_and_loads_taking_every_row(tmp_path: Path) -> None:
    X, y, runs, names = _arrays(2)
    rows = [0, 1]
    params = {"max_epochs": 3, "patience": 2, "width": 4, "hidden": 8, "class_head": "none"}
    model = make_pipeline("sailr-cnn", names[:2], **params).fit(X[:, rows], y, groups=runs)
    expected = model.predict(X[:, rows])
    restricted = restrict(model, names)
    assert (restricted.predict(X) == expected).all()
    sha = save_model(restricted, tmp_path / "net.safetensors")
    loaded = load_model(tmp_path / "net.safetensors", sha)
    assert loaded.input_channel_names_ == names and loaded.channel_names == names[:2]
    assert (loaded.predict(X) == expected).all()
    assert save_model(loaded, tmp_path / "again.safetensors") == sha


def test_bad_selection_options_fail_in_one_line_before_fitting(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    runs_before = len(store.runs.read()) if store.runs.exists() else 0
    base = ["train", "--dataset", "both@1", "--store", str(store.root)]
    assert main([*base, "--pipeline", "minirocket", "--select-channels", "forward",
                 "--select-folds", "1"]) == 1  # fmt: skip
    assert "--select-folds 1: channel selection needs at least 2" in capsys.readouterr().err
    assert main([*base, "--pipeline", "puppy-lr", "--select-channels", "forward"]) == 1
    assert "puppy-lr is a per-step pipeline" in capsys.readouterr().err
    assert (len(store.runs.read()) if store.runs.exists() else 0) == runs_before
