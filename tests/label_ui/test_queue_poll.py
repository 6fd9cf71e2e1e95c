"""The queue's poll reads only what the labels table gained since the last one (the data
files added since), and folds it into the labels it shows: the same labels as a full read,
through other servers' appends, a compaction (and vacuum) between polls, and a delete."""

from __future__ import annotations

import shutil
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from conftest import ingest_cli

from terrainlog.label_ui import SegmentQueue
from terrainlog.labels.current import resolve
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.store import Store
from terrainlog.store.maintenance import optimize_table

T0 = datetime.now(UTC) + timedelta(days=1)  # after the source labels ingest gives


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sample = Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc"
    root = tmp_path_factory.mktemp("ui-poll") / "store"
    runs = [str(sample / "ASPHALT"), str(sample / "SNOW")]
    assert ingest_cli(*runs, "--profile", "husky-borealtc", "--store", str(root)) == 0
    return root


@pytest.fixture
def root(base_store: Path, tmp_path: Path) -> Path:
    shutil.copytree(base_store, tmp_path / "store")
    return tmp_path / "store"


def shown(queue: SegmentQueue) -> tuple[object, ...]:
    return (
        queue.labels,
        queue.label_authors,
        queue.label_origins,
        queue.label_times,
        queue.suggestions,
        queue.estimates,
        queue.conflicts,
        queue.cleared,
    )


def fresh(root: Path) -> SegmentQueue:
    """The queue a server started now shows: the whole table read."""
    return SegmentQueue.open(Store.open(root), kind="patch")


def event(segment: str, label: str | None, author: str, minute: int, **more: object) -> LabelEvent:
    return LabelEvent(segment, label, author, time=T0 + timedelta(minutes=minute), **more)  # type: ignore[arg-type]


def test_poll_reads_only_the_files_other_servers_added(root: Path) -> None:
    store = Store.open(root)
    queue = SegmentQueue.open(store, kind="patch")
    assert queue.labels_read[1] == read_events(store).num_rows > 0  # open: all (source)
    a, b, c = (r.segment_id for r in queue.rows[:3])
    other = Store.open(root)  # another server's store
    history = [event(a, "ice", "ann", 0), event(b, "snow", "ann", 1), event(c, "gravel", "bo", 2)]
    for one in history:
        commit_events(other, [one])
    assert queue.refresh_labels(store)
    assert queue.labels_read == (3, 3)
    before = read_events(store).num_rows
    news = [
        event(a, "snow", "bo", 3),  # bo disagrees with ann on a
        event(b, "ice", "model:r1", 4, origin="model:r1", confidence=0.7),
        event(c, None, "bo", 5, note="contact rejected"),  # cleared by a person
    ]
    for one in news:
        commit_events(other, [one])
    assert queue.refresh_labels(store)
    assert queue.labels_read == (3, 3)  # three commits: their three files, one row each
    assert read_events(store).num_rows == before + 3
    assert queue.labels[a] == "snow" and queue.conflicts[a] == [("ann", "ice"), ("bo", "snow")]
    assert queue.suggestions[b] == ("ice", 0.7) and queue.labels[b] == "snow"
    assert c not in queue.labels and c in queue.cleared
    assert shown(queue) == shown(fresh(root))
    current = resolve(read_events(store), "latest")
    assert queue.labels == dict(
        zip(
            current.column("segment_id").to_pylist(),
            current.column("label").to_pylist(),
            strict=True,
        )
    )
    assert not queue.refresh_labels(store) and queue.labels_read == (0, 0)


def test_a_compaction_and_vacuum_between_polls_neither_lose_nor_double_events(
    root: Path,
) -> None:
    store = Store.open(root)
    queue = SegmentQueue.open(store, kind="patch")
    ids = [r.segment_id for r in queue.rows[:6]]
    other = Store.open(root)
    for i, segment in enumerate(ids):
        commit_events(other, [event(segment, "ice", "ann", i)])
    queue.refresh_labels(store)
    optimize_table(other, other.labels, retention_hours=0.0)  # rewrites, then removes files
    for i, segment in enumerate(ids[:2]):
        commit_events(other, [event(segment, "asphalt", "bo", 10 + i)])
    assert queue.refresh_labels(store)
    total = read_events(store).num_rows
    assert queue.labels_read == (3, total)  # the compacted file and the two new: no rebuild
    assert queue.labels[ids[0]] == "asphalt" and queue.labels[ids[5]] == "ice"
    assert len(queue._fold.seen) == total == len(set(read_events(store).column("event_id")))
    assert shown(queue) == shown(fresh(root))


def test_a_delete_between_polls_reads_the_table_whole(root: Path) -> None:
    store = Store.open(root)
    queue = SegmentQueue.open(store, kind="patch")
    a, b = (r.segment_id for r in queue.rows[:2])
    other = Store.open(root)
    gone = commit_events(other, [event(a, "ice", "ann", 0)]).event_ids
    commit_events(other, [event(b, "snow", "ann", 1)])
    queue.refresh_labels(store)
    assert queue.labels[a] == "ice"
    other.labels.delete("event_id", gone, "drop one event")  # not an append: rows went
    assert queue.refresh_labels(store)
    assert queue.label_origins.get(a) != "human" and queue.labels[b] == "snow"
    assert queue.labels_read[1] == read_events(store).num_rows  # all of it, read again
    assert shown(queue) == shown(fresh(root))
