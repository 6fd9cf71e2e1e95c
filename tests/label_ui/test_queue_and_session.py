"""The labelling UI's queue, actions and reads, without a browser, on a real store."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
from conftest import ingest_cli

from terrainlog.label_ui import LabelSession, LogViews, QueueFilter, SegmentQueue, SessionError
from terrainlog.label_ui.queue import QueueError
from terrainlog.label_ui.views import reduce_minmax
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.store import Store


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory, sample_dir_module: Path) -> Path:
    root = tmp_path_factory.mktemp("ui-queue") / "store"
    runs = [str(sample_dir_module / "ASPHALT"), str(sample_dir_module / "SNOW")]
    assert ingest_cli(*runs, "--profile", "husky-borealtc", "--store", str(root)) == 0
    return root


@pytest.fixture(scope="module")
def sample_dir_module() -> Path:
    return Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc"


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Store:
    shutil.copytree(base_store, tmp_path / "store")
    return Store.open(tmp_path / "store")


def test_queue_orders_unlabelled_first_and_filters(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    ids = queue.ordered(QueueFilter())
    assert len(ids) == len(queue) > 10
    first = ids[0]
    session = LabelSession(store, queue)
    session.label([first], "ice", "ann")
    after = queue.ordered(QueueFilter())
    unlabelled = [s for s in after if s not in queue.labels]
    assert after[: len(unlabelled)] == unlabelled  # still unlabelled ones first
    assert first not in unlabelled and queue.labels[first] == "ice"
    labelled = queue.ordered(QueueFilter(state="labelled"))
    assert first in labelled
    snow = queue.ordered(QueueFilter(source_label="snow"))
    assert snow and all(queue.row(s).source_label == "snow" for s in snow)
    one_log = queue.row(first).log_name
    assert all(queue.row(s).log_name == one_log for s in queue.ordered(QueueFilter(log=one_log)))


def test_queue_sorts_by_model_confidence_and_disagreement(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    a, b, c = queue.ordered(QueueFilter(order="by log"))[:3]
    source = queue.labels[a]
    other = "ice" if source != "ice" else "snow"
    commit_events(
        store,
        [
            LabelEvent(a, source, "model", origin="model:run1", confidence=0.9),
            LabelEvent(b, other, "model", origin="model:run1", confidence=0.8),
            LabelEvent(c, source, "model", origin="model:run1", confidence=0.2),
        ],
    )
    assert queue.refresh_labels(store)
    assert queue.ordered(QueueFilter(order="least confident"))[:3] == [c, b, a]
    assert queue.ordered(QueueFilter(order="disagrees with model"))[0] == b
    assert not queue.refresh_labels(store)  # nothing new


def test_least_confident_log_by_log_deals_out_each_logs_least_confident_in_turn(
    store: Store,
) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    by_log = queue.ordered(QueueFilter(order="by log"))
    logs = sorted({queue.row(s).log_name for s in by_log})
    assert len(logs) == 2
    first = [s for s in by_log if queue.row(s).log_name == logs[0]][:3]
    second = [s for s in by_log if queue.row(s).log_name == logs[1]][:2]
    doubts = dict(zip([*first, *second], [0.1, 0.2, 0.3, 0.5, 0.6], strict=True))
    commit_events(
        store,
        [
            LabelEvent(s, "ice", "model", origin="model:run1", confidence=c)
            for s, c in doubts.items()
        ],
    )
    assert queue.refresh_labels(store)
    plain = queue.ordered(QueueFilter(order="least confident"))
    dealt = queue.ordered(QueueFilter(order="least confident, log by log"))
    assert plain[:5] == [*first, *second]
    assert dealt[:5] == [first[0], second[0], first[1], second[1], first[2]]
    assert sorted(dealt) == sorted(plain)  # the same segments, only their order differs
    assert set(dealt[5:]).isdisjoint(doubts)  # those without a suggestion come after


def test_run_of_patches_labelled_in_one_action_and_undone(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    start = queue.ordered(QueueFilter(order="by log"))[2]
    run = queue.following(start, 4)
    rows = [queue.row(s) for s in run]
    assert [r.start_index for r in rows] == sorted(r.start_index for r in rows)
    assert all(r.log_id == rows[0].log_id for r in rows)
    before = [queue.labels.get(s) for s in run]
    session = LabelSession(store, queue)
    action = session.label(run, "gravel", "ann", attributes={"softness": 0.3}, note="stones")
    events = read_events(store)
    mine = events.filter(pc.equal(events.column("author"), "ann")).to_pylist()
    assert sorted(e["segment_id"] for e in mine) == sorted(run)
    assert all(e["attributes"] == '{"softness": 0.3}' and e["note"] == "stones" for e in mine)
    session.undo(action, "ann")
    assert [queue.labels.get(s) for s in run] == before
    fresh = SegmentQueue.open(store, kind="patch")  # what another session reads
    assert [fresh.labels.get(s) for s in run] == before


def test_bad_actions_are_refused_and_append_nothing(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    session = LabelSession(store, queue)
    count = read_events(store).num_rows
    segment = queue.rows[0].segment_id
    with pytest.raises(SessionError, match="not in the taxonomy"):
        session.label([segment], "lava", "ann")
    with pytest.raises(SessionError, match="unknown segment"):
        session.label(["nope"], "ice", "ann")
    with pytest.raises(SessionError, match="softness"):
        session.label([segment], "ice", "ann", attributes={"softness": 7.0})
    with pytest.raises(SessionError, match="did not move"):
        row = queue.row(segment)
        session.correct(segment, row.start_index, row.end_index, "ann")
    assert read_events(store).num_rows == count
    with pytest.raises(QueueError, match="no contact segments"):
        SegmentQueue.open(store, kind="contact")


def test_windowed_read_matches_the_whole_log(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    row = queue.rows[len(queue) // 2]
    views = LogViews(store)
    window = views.window(row.log_id, row.start_index, row.end_index, ["imu", "wheels"], 50)
    whole = views.log(row.log_id).read_all()
    for channel, (fields, values) in window.series.items():
        expected = whole[channel].values[:, window.first : window.stop]
        assert fields == whole[channel].fields
        np.testing.assert_array_equal(
            values, np.where(whole[channel].valid[window.first : window.stop], expected, np.nan)
        )
    assert window.first == max(row.start_index - 50, 0)
    path = views.path(row.log_id)
    assert path.source == "distance"  # BorealTC has no odometry or DGPS
    views.close()


def test_minmax_reduction_keeps_every_peak() -> None:
    times = np.arange(100_000, dtype=np.float64)
    values = np.sin(times / 1000)[None, :]
    values[0, 12_345] = 50.0
    values[0, 54_321] = -50.0
    t, v = reduce_minmax(times, values, 1000)
    assert v.shape == (1, 2000) and len(t) == 2000
    assert v.max() == 50.0 and v.min() == -50.0
    assert np.all(np.diff(t) >= 0)


def test_a_dataset_version_limits_the_queue(store: Store) -> None:
    from terrainlog.datasets import DatasetSpec, create_dataset, load_index

    spec = DatasetSpec(kind="window", filters=("terrain == 'snow'",), folds=1)
    version = create_dataset(store, "snow", spec).version
    _info, index = load_index(store, version.ref)
    ids = set(index.frame["segment_id"].astype(str))
    queue = SegmentQueue.open(store, segment_ids=ids)
    assert {r.segment_id for r in queue.rows} == ids
    assert {r.kind for r in queue.rows} == {"window"}


def test_label_command_errors_name_the_problem(
    store: Store, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.cli import main

    assert main(["label", "--store", str(store.root / "missing")]) == 1
    assert "no terrainlog store here" in capsys.readouterr().err
    assert main(["label", "--store", str(store.root), "--segments", "contact"]) == 1
    assert "no contact segments; the store has: patch, window" in capsys.readouterr().err
    assert main(["label", "--store", str(store.root), "--dataset", "nothing@1"]) == 1
    assert "nothing" in capsys.readouterr().err


def test_serving_beyond_loopback_names_the_addresses_and_warns_without_a_token(
    store: Store,
) -> None:
    from harness import LabelServer

    server = LabelServer(store.root, "--segments", "patch", "--host", "0.0.0.0").start()
    try:
        text = "".join(server.output)
        assert "browsers must address this server as 127.0.0.1" in text
        assert f"at http://127.0.0.1:{server.port}/?token=" in text
        assert "anyone who can reach this machine can label" not in text
    finally:
        server.kill()
    args = ("--segments", "patch", "--host", "0.0.0.0", "--no-token")
    server = LabelServer(store.root, *args).start()
    try:
        text = "".join(server.output)
        assert "without a token: anyone who can reach this machine can label" in text
        assert "?token=" not in text
    finally:
        server.kill()


def test_typed_terrains_join_the_taxonomy_unless_it_is_kept_fixed(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    fixed = LabelSession(store, queue, fixed_taxonomy=True)
    assert fixed.add_terrain("ice") is False  # a terrain it has: fine either way
    with pytest.raises(SessionError, match=r"'lava'.*--fixed-taxonomy.*labels taxonomy add lava"):
        fixed.add_terrain("lava")
    assert "lava" not in fixed.taxonomy.terrains
    open_ = LabelSession(store, queue)
    assert open_.add_terrain("lava") is True
    assert "lava" in LabelSession(store, queue).taxonomy.terrains
