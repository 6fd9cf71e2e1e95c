"""Datasets with step targets: every segment a sequence, every time step its own label.

On the bundled BorealTC sample (six runs; MIXED/00's wheel file labels each row) with 5 s
windows added: the steps of MIXED's windows carry the per-row labels of its source_label
channel, the other runs' steps their folder's terrain, a human label covers the whole
segment, and a version loads the same step labels again after more labels arrive.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import snapshot
from dataset_helpers import append_labels, label_event, sample_store

from terrainlog.datasets import DatasetError, DatasetSpec, create_dataset, load_dataset
from terrainlog.datasets.describe import describe
from terrainlog.datasets.steps import (
    NO_LABEL,
    SOURCE_CHANNEL,
    StepTruth,
    run_sequences,
    truth_label_events,
    truth_step_labels,
)
from terrainlog.labels.events import append_events
from terrainlog.segment.spec import WindowSpec
from terrainlog.segment.stored import segment_stored
from terrainlog.store import Store

STEPS = DatasetSpec(
    kind="window",
    filters=("param.length_s == 5",),
    channels=("wheels",),
    folds=2,
    targets="step",
)


@pytest.fixture(scope="module")
def windows_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = sample_store(tmp_path_factory.mktemp("steps"))
    segment_stored(Store.open(root), WindowSpec(length_s=5.0, stride_s=5.0))
    return root


@pytest.fixture
def root(windows_store: Path, tmp_path: Path) -> Path:
    import shutil

    copy = tmp_path / "store"
    shutil.copytree(windows_store, copy)
    return copy


def _source_codes(store: Store, log_name: str, classes: tuple[str, ...]) -> np.ndarray:
    """The log's per-row labels read directly, as codes into classes (-1: none)."""
    import json

    row = next(r for r in store.logs_table().to_pylist() if r["name"] == log_name)
    with store.open_log(row) as log:
        names = json.loads(log.metadata["terrainlog"]["label_names"])[SOURCE_CHANNEL]
        samples = log.read(SOURCE_CHANNEL)
    codes = np.full(samples.values.shape[1], NO_LABEL)
    for i, (value, ok) in enumerate(zip(samples.values[0], samples.valid, strict=True)):
        if ok and value >= 0 and names[int(value)] in classes:  # -1: a blank row
            codes[i] = classes.index(names[int(value)])
    return codes


def test_steps_carry_the_source_rows_or_the_segment_label(root: Path) -> None:
    store = Store.open(root)
    version = create_dataset(store, "steps", STEPS).version
    assert version.spec.targets == "step"
    assert any("one per time step" in line for line in describe(version))
    data = load_dataset(store, version.ref)
    assert data.per_step and data.step_y is not None
    assert data.step_y.shape == (len(data), data.X.shape[2])
    names = data.segments.column("log_name").to_pylist()
    starts = data.segments.column("start_index").to_pylist()
    mixed = _source_codes(store, "MIXED/00", data.classes)
    mixed_rows = [i for i, n in enumerate(names) if n == "MIXED/00"]
    assert mixed_rows
    varied = 0
    for i in mixed_rows:
        expected = mixed[starts[i] : starts[i] + data.X.shape[2]]
        assert np.array_equal(data.step_y[i], expected)
        varied += len(set(data.step_y[i].tolist())) > 1
    assert varied > 0  # some windows hold a terrain change or unlabelled rows
    for i, name in enumerate(names):
        if name != "MIXED/00":
            assert set(data.step_y[i].tolist()) == {int(data.y[i])}


def test_a_human_label_covers_every_step_and_versions_stay_fixed(root: Path) -> None:
    store = Store.open(root)
    first = create_dataset(store, "steps", STEPS).version
    before = load_dataset(store, first.ref)
    names = before.segments.column("log_name").to_pylist()
    mixed = next(
        i
        for i, n in enumerate(names)
        if n == "MIXED/00" and len(set(before.step_y[i].tolist())) > 1  # type: ignore[index]
    )
    segment = before.segments.column("segment_id")[mixed].as_py()
    other = next(c for c in before.classes if c != before.classes[before.y[mixed]])
    append_labels(root, [label_event(segment, other)])
    assert np.array_equal(load_dataset(store, first.ref).step_y, before.step_y)  # type: ignore[arg-type]
    second = create_dataset(store, "steps", STEPS).version
    after = load_dataset(store, second.ref)
    position = after.segments.column("segment_id").to_pylist().index(segment)
    assert set(after.step_y[position].tolist()) == {after.classes.index(other)}  # type: ignore[index]


def test_step_targets_refuse_resampled_segments_and_unknown_targets(root: Path) -> None:
    store = Store.open(root)
    before = snapshot(root)
    patches = DatasetSpec(kind="patch", channels=("wheels",), length=64, folds=2, targets="step")
    with pytest.raises(DatasetError, match="step targets need segments of one length"):
        create_dataset(store, "patches", patches)
    with pytest.raises(DatasetError, match="targets 'steps': expected one of segment, step"):
        create_dataset(store, "bad", DatasetSpec(kind="window", targets="steps"))
    assert snapshot(root) == before


def test_segment_targets_load_no_step_labels(root: Path) -> None:
    store = Store.open(root)
    spec = DatasetSpec(kind="window", filters=STEPS.filters, channels=("wheels",), folds=2)
    data = load_dataset(store, create_dataset(store, "plain", spec).version.ref)
    assert data.step_y is None and not data.per_step
    assert data.info.spec.targets == "segment"


# --- whole runs of different lengths as sequences -----------------------------------------


def _log_row(store: Store, name: str) -> dict:  # type: ignore[type-arg]
    return next(r for r in store.logs_table().to_pylist() if r["name"] == name)


def test_whole_runs_keep_their_own_lengths_with_nan_past_each_end(root: Path) -> None:
    store = Store.open(root)
    data = load_dataset(store, create_dataset(store, "steps", STEPS).version.ref)
    runs = run_sequences(data)
    lengths = runs.segments.column("samples").to_numpy()
    names = runs.segments.column("log_name").to_pylist()
    assert len(set(lengths.tolist())) > 2  # runs of unequal length, none cut to another's
    assert runs.X.shape == (len(runs), data.X.shape[1], lengths.max())
    whole = data.valid.all(axis=1)
    starts = data.segments.column("start_index").to_numpy()
    window = data.X.shape[2]
    for k, name in enumerate(names):
        n = int(lengths[k])
        first = int(runs.segments.column("start_index")[k].as_py())
        assert np.isnan(runs.X[k, :, n:]).all() and not np.isnan(runs.X[k, :, :n]).any()
        assert runs.valid[k, :n].all() and not runs.valid[k, n:].any()
        assert (runs.step_y[k, n:] == NO_LABEL).all()  # type: ignore[index]
        with store.open_log(_log_row(store, name)) as log:
            wheels = log.read_many({"wheels": list(log.channels["wheels"].fields)})["wheels"]
        expected = wheels.values[:, first : first + n].astype(runs.X.dtype)
        assert np.array_equal(runs.X[k, :, :n], expected)  # the log's own samples, in order
        members = [
            i
            for i, x in enumerate(data.segments.column("log_name").to_pylist())
            if x == name and whole[i] and first <= starts[i] < first + n
        ]
        assert n == int(starts[members[-1]]) + window - first  # every whole window, joined
        for i in members:
            offset = int(starts[i]) - first
            assert np.array_equal(runs.step_y[k, offset : offset + window], data.step_y[i])  # type: ignore[index]
    codes = _source_codes(store, "MIXED/00", data.classes)
    mixed = [k for k, name in enumerate(names) if name == "MIXED/00"]
    for k in mixed:  # its per-row labels, a stretch of labelled windows per sequence
        n, first = int(lengths[k]), int(runs.segments.column("start_index")[k].as_py())
        assert np.array_equal(runs.step_y[k, :n], codes[first : first + n])  # type: ignore[index]
    joined = runs.segments.column("joined_segments").to_numpy()
    in_mixed = np.asarray([x == "MIXED/00" for x in data.segments.column("log_name").to_pylist()])
    assert joined[mixed].sum() == int(whole[in_mixed].sum())  # every whole window is in a run
    assert joined[mixed].max() > 10
    assert set(runs.folds.tolist()) == set(data.folds.tolist())


def test_a_per_step_pipeline_trains_on_whole_runs_of_unequal_length(root: Path) -> None:
    from terrainlog.jobs.train import score_steps
    from terrainlog.models.puppy import PuppyELMClassifier

    store = Store.open(root)
    runs = run_sequences(load_dataset(store, create_dataset(store, "steps", STEPS).version.ref))
    model = PuppyELMClassifier(channel_names=runs.channel_names, n_nodes=30)
    model.fit(runs.X, runs.y, step_labels=runs.step_y, step_valid=runs.step_y >= 0)  # type: ignore[operator]
    predicted = model.predict_steps(runs.X)
    assert predicted.shape == runs.step_y.shape  # type: ignore[union-attr]
    metrics = score_steps(runs.step_y, predicted, runs.classes)
    assert metrics is not None
    alone = [
        model.predict_steps(runs.X[k : k + 1, :, : int(n)])[0]
        for k, n in enumerate(runs.segments.column("samples").to_pylist())
    ]
    for k, steps in enumerate(alone):  # a run in the padded batch is classified as alone
        assert np.array_equal(predicted[k, : len(steps)], steps)


def test_runs_need_step_targets(root: Path) -> None:
    store = Store.open(root)
    spec = DatasetSpec(kind="window", filters=STEPS.filters, channels=("wheels",), folds=2)
    data = load_dataset(store, create_dataset(store, "plain", spec).version.ref)
    with pytest.raises(DatasetError, match="need step targets"):
        run_sequences(data)


# --- the simulator's per-sample truth as the label source -----------------------------------


@pytest.fixture(scope="module")
def two_terrain_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, StepTruth, str]:
    """A SYNTHETIC quadruped walking over asphalt then sand patches (3 m each, 0.5 m/s) in
    one 30 s run at 50 Hz, ingested; its 2.56 s windows labelled by the truth's majority."""
    from terrainlog.cli import main
    from terrainlog.simulate import load_truth, simulate

    work = tmp_path_factory.mktemp("sim-steps")
    log = simulate(
        work / "sim",
        robot="quadruped",
        duration_s=30.0,
        rate_hz=50.0,
        terrains=["asphalt", "sand"],
        seed=3,
        name="two-terrains",
    )
    root = work / "store"
    args = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(root)]
    assert main([*args, "--no-progress", "--jobs", "1"]) == 0
    truth = load_truth(log)
    step_truth = StepTruth(truth.time_ns, truth.terrain)
    store = Store.open(root)
    (name,) = [r["name"] for r in store.logs_table().to_pylist()]
    windows = [r for r in store.segments_table().to_pylist() if r["kind"] == "window"]
    events = truth_label_events(store, windows, {name: step_truth})
    assert len(events) == len(windows) and {e.label for e in events} == {"asphalt", "sand"}
    append_events(store, events)
    return root, step_truth, name


def test_simulator_truth_labels_switch_where_the_simulator_switched(
    two_terrain_run: tuple[Path, StepTruth, str],
) -> None:
    root, truth, name = two_terrain_run
    store = Store.open(root)
    spec = DatasetSpec(
        kind="window",
        filters=("param.length_s == 2.56",),
        channels=("taxels",),
        folds=1,
        targets="step",
    )
    data = load_dataset(store, create_dataset(store, "sim", spec).version.ref)
    labelled = truth_step_labels(store, data, {name: truth})
    assert labelled.step_y is not None and data.step_y is not None
    switches = np.flatnonzero(truth.labels[1:] != truth.labels[:-1]) + 1
    assert len(switches) >= 3  # asphalt, sand, asphalt, sand ...
    truth_codes = np.asarray([data.classes.index(t) for t in truth.labels])
    starts = data.segments.column("start_index").to_numpy()
    width = data.X.shape[2]
    straddling = 0
    for i, start in enumerate(starts.tolist()):
        assert np.array_equal(labelled.step_y[i], truth_codes[start : start + width])
        inside = switches[(switches > start) & (switches < start + width)]
        if len(inside):  # the segment's own label names one terrain for every step
            straddling += 1
            assert len(set(data.step_y[i].tolist())) == 1
            changes = np.flatnonzero(np.diff(labelled.step_y[i])) + 1
            assert np.array_equal(changes + start, inside)
    assert straddling >= len(switches)
    run = run_sequences(labelled)
    assert len(run) == 1 and run.step_y is not None  # one run, the overlapping windows joined
    first = int(run.segments.column("start_index")[0].as_py())
    n = int(run.segments.column("samples")[0].as_py())
    changes = np.flatnonzero(np.diff(run.step_y[0, :n])) + 1 + first
    assert np.array_equal(changes, switches[(switches > first) & (switches < first + n)])


def test_a_truth_must_name_logs_of_the_version(
    two_terrain_run: tuple[Path, StepTruth, str],
) -> None:
    root, truth, _name = two_terrain_run
    store = Store.open(root)
    spec = DatasetSpec(
        kind="window",
        channels=("taxels",),
        folds=1,
        targets="step",
        filters=("param.length_s == 2.56",),
    )
    data = load_dataset(store, create_dataset(store, "sim", spec).version.ref)
    with pytest.raises(DatasetError, match="no log named 'elsewhere'"):
        truth_step_labels(store, data, {"elsewhere": truth})
    with pytest.raises(DatasetError, match="stamps must increase"):
        StepTruth(truth.time_ns[::-1].copy(), truth.labels)
