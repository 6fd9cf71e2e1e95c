"""`dataset create --split meta.user` with fewer users than the default 5 folds: one fold per
user, and create says so; an explicit `--folds 5` stays an error that says what works. The
CSV files are named TERRAIN_USER.csv (no trial number: each file is a run)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli
from dataset_helpers import dataset_cli

from terrainlog.cli import main
from terrainlog.datasets import Catalog, load_dataset
from terrainlog.datasets.folds import fitted_folds
from terrainlog.store import Store

PROFILE = """\
name: imu-users
format: csv
rate_hz: 50
csv:
  files:
    imu:
      pattern: '(?P<terrain>[a-z]+)_(?P<user>[a-z]+)\\.csv'
      time: {column: t, unit: s}
channels:
  imu:
    from: {file: imu}
    required: true
    fields:
      linear_acceleration.x: {column: ax, unit: m/s^2}
      linear_acceleration.y: {column: ay, unit: m/s^2}
      linear_acceleration.z: {column: az, unit: m/s^2}
terrain: {group: terrain}
segments:
  - kind: window
    length_s: 1.0
    stride_s: 1.0
"""

USERS = ("alice", "bob", "carol", "dan")


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("default-folds")
    data = base / "walks"
    data.mkdir()
    rng = np.random.default_rng(0)
    for terrain in ("grass", "gravel"):
        for user in USERS:
            rows = 150
            pd.DataFrame(
                {
                    "t": np.arange(rows) / 50,
                    "ax": rng.normal(0, 0.2, rows),
                    "ay": rng.normal(0, 0.2, rows),
                    "az": 9.81 + rng.normal(0, 0.2, rows),
                }
            ).to_csv(data / f"{terrain}_{user}.csv", index=False)
    (base / "p.yaml").write_text(PROFILE)
    store = base / "store"
    assert ingest_cli(str(data), "--profile", str(base / "p.yaml"), "--store", str(store)) == 0
    return store


def test_fewer_groups_than_the_default_folds_get_one_fold_each(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        dataset_cli(
            "create", "loo", "--segments", "window", "--split", "meta.user", "--store", root
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "created loo@1: 24 window segments, 2 labels, 4 groups in 4 folds" in out
    assert (
        "note: 4 folds, one per user: --split meta.user gives 4 users, fewer than the default "
        "5 folds (--folds N chooses)" in out.splitlines()
    )
    data = load_dataset(root, "loo@1")
    assert data.info.spec.folds == 4
    folds_of = {u: set(data.folds[data.groups == u].tolist()) for u in USERS}
    assert sorted(f for (f,) in folds_of.values()) == [0, 1, 2, 3]  # one user per fold

    # the same request again: the newest version already is it, and the note repeats
    assert (
        dataset_cli(
            "create",
            "loo",
            "--segments",
            "window",
            "--split",
            "meta.user",
            "--json",
            "--store",
            root,
        )
        == 0
    )
    again = json.loads(capsys.readouterr().out)
    assert not again["created"] and again["folds"] == 4 and again["version"] == 1
    assert again["notes"] and again["notes"][0].startswith("4 folds, one per user")


def test_explicit_folds_beyond_the_groups_stay_an_error(
    root: Path,
    capsys: pytest.CaptureFixture[str],
    store_snapshot: Callable[[Path], dict[str, tuple[int, int]]],
) -> None:
    before = store_snapshot(root)
    argv = ["create", "five", "--segments", "window", "--split", "meta.user", "--folds", "5"]
    assert dataset_cli(*argv, "--store", root) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        "terrainlog: error: 4 groups cannot fill 5 folds without splitting a group: --split "
        "meta.user gives 4 users (alice, bob, carol, dan); use --folds 4 or fewer, or leave "
        "out --folds for one fold per group"
    )
    assert store_snapshot(root) == before
    assert "five" not in {v.name for v in Catalog(Store.open(root)).all_versions()}


def test_default_folds_by_run_are_unchanged_with_enough_groups() -> None:
    assert fitted_folds(8) == 5 and fitted_folds(5) == 5
    assert fitted_folds(4) == 4 and fitted_folds(2) == 2
    assert fitted_folds(1) == 1  # one group: one fold (a version to look at), train refuses it


def test_one_group_makes_one_fold_that_train_refuses_saying_why(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["create", "alice", "--segments", "window", "--split", "meta.user"]
    assert dataset_cli(*argv, "--filter", "meta.user == 'alice'", "--store", root) == 0
    out = capsys.readouterr().out
    assert "2 labels, 1 group in 1 fold" in out
    assert "note: 1 fold: --split meta.user gives one user" in out
    train = ["train", "--dataset", "alice@1", "--pipeline", "alof-adaboost", "--store", str(root)]
    assert main([*train, "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "dataset alice@1 has one fold: out-of-fold scores need at least two groups" in err
