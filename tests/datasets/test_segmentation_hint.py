"""Two contact segmentations in one store (the sim-hexapod profile cuts stance phases by force
threshold and by the accelerometer sign rule): `dataset create` names the parameter that
tells them apart, and the filter it suggests chooses exactly one of them."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from conftest import ingest_cli
from dataset_helpers import append_labels, dataset_cli, label_event

from terrainlog.datasets import load_index
from terrainlog.datasets.filters import apply_filters, parse_filter, telling_filters
from terrainlog.simulate import simulate
from terrainlog.store import Store


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("two-contacts")
    log = simulate(out, robot="hexapod", duration_s=12.0, seed=3)
    store = out / "store"
    assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(store)) == 0
    contacts = [s for s in Store.open(store).segments_table().to_pylist() if s["kind"] == "contact"]
    rules = {json.loads(s["params"])["rule"] for s in contacts}
    assert rules == {"force_threshold", "accel_sign"}
    labels = ("grass", "gravel")
    append_labels(
        store, [label_event(s["segment_id"], labels[i % 2], i) for i, s in enumerate(contacts)]
    )
    return store


def test_the_error_names_the_parameter_that_differs(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["create", "c", "--segments", "contact", "--length", "69", "--folds", "1"]
    assert dataset_cli(*argv, "--store", root) == 1
    err = capsys.readouterr().err
    assert "come from 2 segmentations" in err
    assert "param.rule tells them apart: choose one with " in err
    assert "param.length_m" not in err  # a patch parameter, which contacts do not have
    suggested = re.findall(r"--filter '([^']+)'", err)
    assert sorted(suggested) == ["param.rule == accel_sign", "param.rule == force_threshold"]

    for number, text in enumerate(sorted(suggested), start=1):
        assert dataset_cli(*argv, "--filter", text, "--store", root) == 0, text
        capsys.readouterr()
        _info, index = load_index(Store.open(root), f"c@{number}")
        rules = {json.loads(p)["rule"] for p in index.frame["params"]}
        assert rules == {text.split("== ")[1]}


def test_without_one_telling_parameter_each_gets_the_few_that_choose_it() -> None:
    specs = [
        {"kind": "patch", "length_m": 0.3, "source": "wheels"},
        {"kind": "patch", "length_m": 0.5, "source": "wheels"},
        {"kind": "patch", "length_m": 0.3, "source": "gnss"},
    ]
    texts = [json.dumps(s) for s in specs]
    choices = telling_filters(texts, ["length_m", "source"])
    assert choices == [
        ["param.length_m == 0.3", "param.source == wheels"],
        ["param.length_m == 0.5"],
        ["param.length_m == 0.3", "param.source == gnss"],
    ]
    frame = pd.DataFrame({"params": texts * 2})
    for i, chosen in enumerate(choices):
        kept = apply_filters(frame, [parse_filter(t) for t in chosen])
        assert kept.tolist() == [j % 3 == i for j in range(6)]
