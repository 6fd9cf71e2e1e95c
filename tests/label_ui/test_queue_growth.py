"""The queue's time windows a robot stood still through come last (BorealTC's real MIXED
run starts with 43 s of standing), and a running queue (and label server) takes in the
segments of logs ingested after it opened."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import pytest
from conftest import ingest_cli

from terrainlog.label_ui.app import LabelApp
from terrainlog.label_ui.queue import QueueFilter, SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.views import LogViews
from terrainlog.store import Store
from terrainlog.store.maintenance import optimize_table

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc"


def ingest(root: Path, run: str) -> None:
    assert ingest_cli(str(SAMPLE / run), "--profile", "husky-borealtc", "--store", str(root)) == 0


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Store:
    root = tmp_path_factory.mktemp("ui-still") / "store"
    ingest(root, "MIXED")
    return Store.open(root)


def test_a_window_the_robot_stood_still_through_is_not_shown_first(mixed: Store) -> None:
    queue = SegmentQueue.open(mixed, kind="window")
    by_time = [queue.row(s) for s in queue.ordered(QueueFilter(order="by log"))]
    still = [r for r in by_time if r.start_m == r.end_m]  # 0 m moved in a 2.56 s window
    assert by_time[0] in still and len(still) > 10  # the run starts standing
    assert {r.segment_id for r in still} <= queue.standing
    first = queue.row(queue.ordered(QueueFilter())[0])
    assert first.end_m is not None and first.start_m is not None
    assert first.end_m - first.start_m > 0.05  # the first shown moves
    todo = [r for r in by_time if r.segment_id not in queue.labels]
    moving = [r for r in todo if r.segment_id not in queue.standing]
    assert first == moving[0]  # the earliest unlabelled window the robot moved through
    order = queue.ordered(QueueFilter())
    assert min(order.index(r.segment_id) for r in still) >= len(moving)  # after all of them


def test_patches_stand_still_by_their_time_as_before(mixed: Store) -> None:
    queue = SegmentQueue.open(mixed, kind="patch")
    first = min(queue.rows, key=lambda r: r.start_index)  # 0.3 m over 43 s
    assert first.segment_id in queue.standing
    quick = [r for r in queue.rows if (r.end_ns - r.start_ns) / 1e9 < 2]
    assert quick and not {r.segment_id for r in quick} & queue.standing


@pytest.fixture
def asphalt(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    ingest(root, "ASPHALT")
    return root


def test_a_running_queue_takes_in_a_log_ingested_since(asphalt: Path) -> None:
    store = Store.open(asphalt)
    queue = SegmentQueue.open(store, kind="patch")
    before = set(queue.log_names())
    table = queue.table
    assert queue.refresh_segments(store) == []  # nothing new: the same table, nothing read
    assert queue.table is table
    ingest(asphalt, "SNOW")  # another process's ingest, as far as the queue knows
    added = queue.refresh_segments(store)
    queue.refresh_labels(store)  # its source labels, as the server's poller reads them next
    fresh = SegmentQueue.open(Store.open(asphalt), kind="patch")
    held = set(table.column("segment_id").to_pylist())
    assert added and set(added) == {r.segment_id for r in fresh.rows} - held
    assert sorted(queue.rows, key=str) == sorted(fresh.rows, key=str)  # the same rows
    assert [r.segment_id for r in queue.rows][-len(added) :] == added  # the new ones last
    assert set(queue.log_names()) - before == {"SNOW/00"}
    assert {queue.row(s).kind for s in added} == {"patch"}  # the queue's kind only
    assert queue.ordered(QueueFilter()) == fresh.ordered(QueueFilter())
    assert queue.standing == fresh.standing
    assert queue.refresh_segments(store) == []


def test_a_label_server_s_poller_takes_in_a_new_log(asphalt: Path) -> None:
    store = Store.open(asphalt)
    app = LabelApp(
        LabelSession(store, SegmentQueue.open(store, kind="window")), LogViews(store), port=0
    )
    try:
        count = len(app.queue)
        ingest(asphalt, "SNOW")
        fresh = SegmentQueue.open(Store.open(asphalt), kind="window")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "SNOW/00" not in app.queue.log_names():
            time.sleep(0.05)
        assert "SNOW/00" in app.queue.log_names()
        new = [r for r in app.queue.rows if r.log_name == "SNOW/00"]
        assert new == [r for r in fresh.rows if r.log_name == "SNOW/00"]  # its windows
        assert len(app.queue) == count + len(new) == len(fresh)
        assert app.views.log(new[0].log_id).sample_count > 0  # the views know the log too
    finally:
        app.stop()


def test_a_compaction_of_the_segments_table_adds_nothing_twice(asphalt: Path) -> None:
    store = Store.open(asphalt)
    queue = SegmentQueue.open(store, kind="patch")
    ingest(asphalt, "SNOW")
    other = Store.open(asphalt)
    optimize_table(other, other.segments, retention_hours=0.0)  # one file: rewritten rows
    before = len(queue)
    added = queue.refresh_segments(store)
    fresh = SegmentQueue.open(Store.open(asphalt), kind="patch")
    assert len(queue) == len(fresh) == before + len(added)  # each segment once
    assert sorted(r.segment_id for r in queue.rows) == sorted(r.segment_id for r in fresh.rows)
    assert {queue.row(s).log_name for s in added} == {"SNOW/00"}
    optimize_table(other, other.segments, retention_hours=0.0)
    assert queue.refresh_segments(store) == [] and len(queue) == len(fresh)


def _counted(queue: SegmentQueue) -> tuple[tuple[int, int, list[tuple[str, int]]], int]:
    """The progress and the reviewed count, counted whole from the queue's dicts."""
    held = {r.segment_id for r in queue.rows}
    counts = Counter(label for s, label in queue.labels.items() if s in held)
    people = {s for s, o in queue.label_origins.items() if o == "human"} | set(queue.cleared)
    ordered = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    return (sum(counts.values()), len(queue), ordered), len(people & held)


def test_the_progress_kept_up_to_date_is_the_progress_counted_whole(asphalt: Path) -> None:
    """The progress is tallied per change (every page redraws it on every switch: counted
    whole, it was 60% of a label's server time on a store of 17 logs); after saves, a
    relabel, a clear, another writer's events read by a poll and a new log, the tally is
    what a count of the whole queue gives."""
    store = Store.open(asphalt)
    queue = SegmentQueue.open(store, kind="window")
    session = LabelSession(store, queue)
    assert (queue.progress(), queue.reviewed()) == _counted(queue)  # the source labels
    first, second, third = queue.ordered(QueueFilter())[:3]
    session.label([first, second], "gravel", "ann")
    assert (queue.progress(), queue.reviewed()) == _counted(queue)
    session.label([first], "ice", "ann")  # a relabel moves one count to another label
    done = session.label([third], "snow", "ann")
    session.undo(done, "ann")  # back to what it was
    assert (queue.progress(), queue.reviewed()) == _counted(queue)
    other = LabelSession(Store.open(asphalt), SegmentQueue.open(Store.open(asphalt), "window"))
    later = queue.ordered(QueueFilter())[5:9]
    other.label(later, "sand", "bob")  # another server's writer
    queue.refresh_labels(store)
    assert {queue.labels[s] for s in later} == {"sand"}
    assert (queue.progress(), queue.reviewed()) == _counted(queue)
    ingest(asphalt, "SNOW")  # new rows, with their source labels
    queue.refresh_segments(store)
    queue.refresh_labels(store)
    assert (queue.progress(), queue.reviewed()) == _counted(queue)
    assert queue.progress()[1] == len(SegmentQueue.open(Store.open(asphalt), kind="window"))
