"""Datasets with step targets: every segment a sequence, every time step its own label.

On the bundled BorealTC sample (six runs; MIXED/00's wheel file labels each row) with 5 s
windows added: the steps of MIXED's windows carry the per-row labels of its source_label
channel, the other runs' steps their folder's terrain, a human label covers the whole
segment, and a version loads the same step labels again after more labels arrive.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from conftest import snapshot
from dataset_helpers import append_labels, dataset_cli, label_event, sample_store

from terrainlog.datasets import DatasetError, DatasetSpec, create_dataset, load_dataset, load_index
from terrainlog.datasets.arrays import Layout
from terrainlog.datasets.describe import describe
from terrainlog.datasets.model import DatasetVersion
from terrainlog.datasets.steps import (
    NO_LABEL,
    PAD,
    SOURCE_CHANNEL,
    StepTruth,
    own_steps,
    read_padded,
    run_sequences,
    truth_label_events,
    truth_step_labels,
)
from terrainlog.labels.events import append_events
from terrainlog.models.puppy.sequences import as_sequences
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


# --- segments of unequal length padded with a NaN tail (--resample pad) -----------------------

PATCHES = DatasetSpec(
    kind="patch",
    filters=("samples <= 200",),
    channels=("wheels",),
    folds=2,
    targets="step",
)


def _padded(store: Store, name: str = "patches", **changes: object) -> DatasetVersion:
    spec = dataclasses.replace(PATCHES, **changes)  # type: ignore[arg-type]
    return create_dataset(store, name, spec, resample=PAD).version


def _check_padded(store: Store, X: np.ndarray, valid: np.ndarray, side: pa.Table) -> None:
    """Every segment's own samples from its row's start, then NaN on every row and invalid."""
    lengths = side.column("end_index").to_numpy() - side.column("start_index").to_numpy()
    starts = side.column("start_index").to_numpy()
    names = side.column("log_name").to_pylist()
    assert len(set(lengths.tolist())) > 10 and X.shape[2] == lengths.max()
    logs: dict[str, np.ndarray] = {}
    for name in set(names):
        with store.open_log(_log_row(store, name)) as log:
            fields = list(log.channels["wheels"].fields)
            logs[name] = log.read_many({"wheels": fields})["wheels"].values
    for i, (name, n, start) in enumerate(zip(names, lengths, starts, strict=True)):
        expected = logs[name][:, start : start + n].astype(X.dtype)
        assert np.array_equal(X[i, :, :n], expected, equal_nan=True)
        assert np.isnan(X[i, :, n:]).all() and not valid[i, n:].any()
    # the NaN tail is the end mark the per-step pipelines read: the own length of every
    # segment train keeps (those whose own samples are all valid)
    whole = (valid | ~own_steps(lengths, X.shape[2])).all(axis=1)
    assert whole.sum() > 0.9 * len(whole)
    kept = as_sequences(X[whole], X.shape[1], "test").lengths
    assert np.array_equal(kept, lengths[whole])


def test_padded_segments_keep_their_own_samples_and_a_nan_tail(root: Path) -> None:
    store = Store.open(root)
    version = _padded(store)
    assert version.resample == PAD and version.spec.length == version.length
    info, index = load_index(store, version.ref)
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    X, valid = read_padded(store, index.frame, layout)
    _check_padded(store, X, valid, pa.Table.from_pandas(index.frame, preserve_index=False))
    longest = int((index.frame["end_index"] - index.frame["start_index"]).max())
    wider = _padded(store, "wider", length=longest + 40)  # a fixed length: a longer tail
    assert (wider.resample, wider.length) == (PAD, longest + 40)
    again = create_dataset(store, "patches", version.spec, resample=PAD)
    assert not again.created  # the same spec, mode and index: the same version


def test_a_padded_version_loads_with_no_label_past_each_end(root: Path) -> None:
    store = Store.open(root)
    data = load_dataset(store, _padded(store).ref)
    assert data.step_y is not None
    _check_padded(store, data.X, data.valid, data.segments)
    lengths = data.segments.column("samples").to_numpy()
    assert (data.step_y[~own_steps(lengths, data.X.shape[2])] == NO_LABEL).all()
    mixed = _source_codes(store, "MIXED/00", data.classes)
    starts = data.segments.column("start_index").to_numpy()
    for i, name in enumerate(data.segments.column("log_name").to_pylist()):
        n = int(lengths[i])
        if name == "MIXED/00":  # its per-row labels over the patch's own samples
            assert np.array_equal(data.step_y[i, :n], mixed[starts[i] : starts[i] + n])
        else:
            assert set(data.step_y[i, :n].tolist()) == {int(data.y[i])}


def test_a_per_step_pipeline_trains_on_padded_segments_and_never_sees_the_padding(
    root: Path,
) -> None:
    from terrainlog.jobs.train import TrainError, train
    from terrainlog.models.persist import load_model

    store = Store.open(root)
    ref = _padded(store).ref
    data = load_dataset(store, ref)
    result = train(store, ref, "puppy-elm", {"n_nodes": "30"}, allow_untestable=True)
    assert result.left_out_invalid == int((~(data.valid | ~_own(data)).all(axis=1)).sum())
    assert result.step_metrics is not None
    labelled = data.step_y[(data.valid | ~_own(data)).all(axis=1)] >= 0  # type: ignore[index]
    assert sum(sum(row) for row in result.step_metrics.confusion) <= int(labelled.sum())
    (row,) = store.runs.read().to_pylist()
    model = load_model(store.objects.fetch(row["model_sha256"]), row["model_sha256"])
    batch = model.predict_steps(data.X[:40])
    for i in range(40):  # a segment in the padded batch is classified as it is alone
        n = int(data.segments.column("samples")[i].as_py())
        assert np.array_equal(batch[i, :n], model.predict_steps(data.X[i : i + 1, :, :n])[0])
    with pytest.raises(TrainError, match="only the per-step pipelines"):
        train(store, ref, "alof-adaboost", {}, allow_untestable=True)
    _check_predict_pads(store, result.run_id, data.X.shape[2])


def _check_predict_pads(store: Store, run_id: str, length: int) -> None:
    """predict reads the run's segments padded as its version was, leaving out (and
    counting) those longer than the version's length."""
    from terrainlog.jobs.predict import predict_segments

    patches = [r for r in store.segments_table().to_pylist() if r["kind"] == "patch"]
    longer = sum(r["end_index"] - r["start_index"] > length for r in patches)
    done = predict_segments(store, run_id)
    assert longer > 0 and done.left_out_long == longer
    assert done.labelled + done.left_out_invalid == len(patches) - longer
    assert done.labelled > 0.9 * (len(patches) - longer)


def _own(data: object) -> np.ndarray:
    lengths = data.segments.column("samples").to_numpy()  # type: ignore[attr-defined]
    return own_steps(lengths, data.X.shape[2])  # type: ignore[attr-defined]


def test_padding_refuses_a_longer_segment_and_segment_targets(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store.open(root)
    before = snapshot(root)
    with pytest.raises(DatasetError, match=r"longer than --length 100, the longest segment \w+"):
        _padded(store, length=100)
    with pytest.raises(DatasetError, match="--resample pad is for --targets step"):
        _padded(store, targets="segment")
    with pytest.raises(DatasetError, match="--resample 'zero'"):
        create_dataset(store, "patches", PATCHES, resample="zero")
    assert snapshot(root) == before
    args = ["create", "p", "--segments", "patch", "--filter", "samples <= 200", "--store", root]
    args += ["--channels", "wheels", "--folds", "2", "--targets", "step"]
    assert dataset_cli(*args, "--length", "100", "--resample", "pad") == 1
    assert "longer than --length 100" in capsys.readouterr().err
    assert snapshot(root) == before
    assert dataset_cli(*args, "--resample", "pad", "--json") == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["resample"], shown["length"]) == (PAD, _padded(store).length)
