"""The learned pipelines through report and predict, on SYNTHETIC BorealTC-layout CSV runs
(csv_runs.py): the report of a network run draws its training curves (loss and accuracy per
epoch, the epoch kept) and says where early stopping stopped; the report of a
contrastive-attributes run draws the GMM components over the embedded segments; predict
writes the estimated attributes into the label events, named after the store's taxonomy."""

from __future__ import annotations

import dataclasses
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from csv_runs import csv_store

from terrainlog.datasets import load_dataset
from terrainlog.jobs.predict import estimated_attributes, predict_segments
from terrainlog.jobs.report import load_runs, write_report
from terrainlog.jobs.train import train
from terrainlog.labels.taxonomy import builtin_taxonomy, store_taxonomy
from terrainlog.models.learned_plots import stopping_text
from terrainlog.models.persist import load_model
from terrainlog.store import Store

SPECTRAL = {"n_models": "1", "max_epochs": "30", "patience": "3", "batch_size": "8"}
CONTRASTIVE = {"n_iters": "15", "depth": "2", "hidden": "16", "output_dims": "16"}


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return csv_store(tmp_path_factory.mktemp("learned-report"))


@pytest.fixture(scope="module")
def runs(store: Store) -> dict[str, Any]:
    """A spectral-cnn run and a contrastive-attributes run on both@1 (snow untestable)."""
    return {
        name: train(store, "both@1", name, dict(params), allow_untestable=True)
        for name, params in (("spectral-cnn", SPECTRAL), ("contrastive-attributes", CONTRASTIVE))
    }


@pytest.fixture(scope="module")
def report(store: Store, runs: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> str:
    stored = load_runs(store, [run.run_id for run in runs.values()])
    html_path, _md = write_report(store, stored, tmp_path_factory.mktemp("report"))
    return html_path.read_text()


def _figures(report: str, heading: str) -> list[ET.Element]:
    """The SVG figures that follow `heading` in the report, parsed."""
    found = []
    for part in report.split(f"<h3>{heading}</h3>")[1:]:
        match = re.match(r"(<svg.*?</svg>)", part, re.S)
        assert match is not None
        found.append(ET.fromstring(match.group(1)))
    return found


def _tags(svg: ET.Element, tag: str) -> list[ET.Element]:
    return [e for e in svg.iter() if e.tag.rpartition("}")[2] == tag]


def _model(store: Store, run: Any) -> Any:
    return load_model(store.objects.path_of(run.model_sha256), run.model_sha256)


def test_a_network_run_reports_its_curves_and_where_it_stopped(
    store: Store, runs: dict[str, Any], report: str
) -> None:
    curves = _model(store, runs["spectral-cnn"]).curves_
    (curve,) = curves
    epochs = len(curve["train_loss"])
    assert len(curve["train_accuracy"]) == len(curve["val_accuracy"]) == epochs
    assert all(0.0 <= v <= 1.0 for v in curve["train_accuracy"] + curve["val_accuracy"])
    assert curve["max_epochs"] == 30 and 1 <= curve["best_epoch"] <= epochs
    # the curve figures of both runs: the network's two panels, the encoder's loss only
    network, encoder = _figures(report, "Training curves")
    assert len(_tags(network, "polyline")) == 4  # loss and accuracy, training and validation
    assert len(_tags(network, "line")) == 2  # the epoch kept, in both panels
    assert len(_tags(encoder, "polyline")) == 1 and not _tags(encoder, "line")
    assert f"network 1: {stopping_text(curve)}" in report
    assert f"kept epoch {curve['best_epoch']} (validation loss" in report
    if epochs < 30:
        assert f"early stopping after epoch {epochs} of at most 30" in report
    else:
        assert "ran all 30 epochs" in report


def test_stopping_text_says_where_training_stopped() -> None:
    early = {"train_loss": [3.0, 2.0, 1.5, 1.4], "val_loss": [3.0, 2.0, 2.2, 2.4],
             "val_accuracy": [0.3, 0.7, 0.6, 0.6], "best_epoch": 2, "max_epochs": 50}  # fmt: skip
    assert stopping_text(early) == (
        "early stopping after epoch 4 of at most 50; kept epoch 2 (validation loss 2.000, "
        "accuracy 0.700)"
    )
    assert stopping_text({**early, "max_epochs": 4}).startswith("ran all 4 epochs")
    assert stopping_text({"train_loss": [1.0, 0.5]}) == (
        "2 iterations, no validation split (the last weights kept)"
    )


def test_a_contrastive_run_reports_the_gmm_components(
    store: Store, runs: dict[str, Any], report: str
) -> None:
    model = _model(store, runs["contrastive-attributes"])
    (figure,) = _figures(report, "Terrain attributes (GMM)")
    dataset = load_dataset(store, "both@1")
    whole = int(dataset.valid.all(axis=1).sum())
    components = len(model.gmm_means_)
    assert components == 3  # one per terrain of the training labels
    assert len(_tags(figure, "ellipse")) == components
    assert len(_tags(figure, "circle")) == whole + components  # segments, component means
    legend = {t.text for t in _tags(figure, "text")}
    assert {"asphalt", "ice", "snow"} <= legend


def test_predict_writes_the_estimated_attributes(store: Store, runs: dict[str, Any]) -> None:
    run = runs["contrastive-attributes"]
    model = _model(store, run)
    done = predict_segments(store, run.run_id)
    assert done.labelled > 0
    events = store.labels.read().to_pandas()
    mine = events[events.origin == f"model:{run.run_id}"]
    assert len(mine) == done.labelled
    taxonomy = store_taxonomy(store)
    assert list(taxonomy.attributes) == ["softness", "friction"]
    friction = taxonomy.attributes["friction"]
    means = {tuple(np.round(np.clip(m, 0, 1), 9)) for m in model.gmm_means_}
    seen = set()
    for text in mine.attributes:
        values = json.loads(text)
        assert set(values) == {"softness", "friction"}
        coordinate = (values["softness"] - 0.0, values["friction"] / friction.maximum)
        seen.add(tuple(np.round(coordinate, 9)))
        assert not taxonomy.check_attributes(values)
    assert seen <= means and len(seen) >= 2  # each segment: its component's mean
    assert all("GMM component" in json.loads(note)["attributes"] for note in mine.note)


def test_other_models_write_no_attributes(store: Store, runs: dict[str, Any]) -> None:
    run = runs["spectral-cnn"]
    done = predict_segments(store, run.run_id)
    events = store.labels.read().to_pandas()
    mine = events[events.origin == f"model:{run.run_id}"]
    assert len(mine) == done.labelled > 0 and mine.attributes.isna().all()


def test_attribute_names_without_the_taxonomys_attributes(
    store: Store, runs: dict[str, Any]
) -> None:
    model = _model(store, runs["contrastive-attributes"])
    x = load_dataset(store, "both@1").X[:5]
    builtin = builtin_taxonomy()
    none = dataclasses.replace(builtin, attributes={})
    rows, extended = estimated_attributes(model, x, none)
    assert [list(r) for r in rows] == [["attribute_1", "attribute_2"]] * 5
    assert all(not extended.check_attributes(r) for r in rows)
    assert not none.attributes  # the store's taxonomy itself is left as it was
    one = dataclasses.replace(builtin, attributes={"softness": builtin.attributes["softness"]})
    rows, _extended = estimated_attributes(model, x, one)
    assert [list(r) for r in rows] == [["softness", "attribute_2"]] * 5
    raw = model.attributes(x)
    assert [r["softness"] for r in rows] == pytest.approx([r["attribute_1"] for r in raw])
    assert [r["attribute_2"] for r in rows] == pytest.approx([r["attribute_2"] for r in raw])


def test_a_network_report_has_no_attributes_figure(
    store: Store, runs: dict[str, Any], tmp_path: Path
) -> None:
    stored = load_runs(store, [runs["spectral-cnn"].run_id])
    _html, md = write_report(store, stored, tmp_path)
    text = md.read_text()
    assert "Training curves" in text and "Terrain attributes" not in text
