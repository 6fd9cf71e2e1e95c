"""Undo across a restart, without a browser, on a real store: an author's actions rebuilt
from the label events (`LabelSession.recent_actions`), undo of one's own actions only, a
segment another author relabelled since kept, a review undone (its disagreement open again),
and agreement figures that no longer count a label its author undid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
from conftest import ingest_cli

from terrainlog.label_ui import LabelSession, SegmentQueue, SessionError
from terrainlog.labels.agreement import agreement, disagreements, people_labels
from terrainlog.labels.current import resolve
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.labels.spans import label_span
from terrainlog.store import Store

PROFILE = """\
name: undo-history
robot: test
description: one signal at 100 Hz in 2 s windows (undo history tests)
format: csv
rate_hz: 100
csv:
  files:
    run:
      pattern: 'run_(?P<run>\\d+)\\.csv'
      required: true
      time: {column: time, unit: s}
channels:
  imu:
    from: {file: run}
    fields:
      linear_acceleration.x: {column: ax, unit: 'm/s^2'}
segments:
  - kind: window
    length_s: 2.0
    stride_s: 2.0
"""


@pytest.fixture
def root(tmp_path: Path) -> Path:
    runs = tmp_path / "runs"
    runs.mkdir()
    t = np.arange(2000) / 100.0
    np.savetxt(
        runs / "run_01.csv",
        np.column_stack([t, np.sin(t)]),
        fmt="%.5f",
        delimiter=",",
        header="time,ax",
        comments="",
    )
    (tmp_path / "profile.yaml").write_text(PROFILE)
    store = tmp_path / "store"
    assert (
        ingest_cli(str(runs), "--profile", str(tmp_path / "profile.yaml"), "--store", str(store))
        == 0
    )
    return store


def session_of(root: Path) -> LabelSession:
    """A session as a freshly started server opens it."""
    store = Store.open(root)
    return LabelSession(store, SegmentQueue.open(store, kind="window"))


def windows(session: LabelSession) -> list[str]:
    rows = sorted(session.queue.rows, key=lambda r: r.start_index)
    return [r.segment_id for r in rows]


def current(root: Path) -> dict[str, str]:
    rows = resolve(read_events(Store.open(root)), "latest").to_pylist()
    return {r["segment_id"]: r["label"] for r in rows}


def test_after_a_restart_undo_walks_back_the_authors_own_actions_only(root: Path) -> None:
    first = session_of(root)
    w = windows(first)
    first.label([w[0]], "gravel", "ann")
    run = first.label([w[1], w[2]], "ice", "ann")
    first.label([w[3]], "snow", "bob")  # another labeller, in between
    first.label([w[0]], "snow", "ann")
    undone = first.label([w[4]], "grass", "ann")
    first.undo(undone, "ann")  # undone before the restart: not in the rebuilt history
    span = label_span(
        first.store, first.queue.row(w[6]).log_id, 12.0, 16.0, "sand", "ann", "window"
    )

    again = session_of(root)  # the restart
    actions = again.recent_actions("ann")
    assert [(a.kind, a.labels) for a in actions] == [
        ("label", ("gravel",)),
        ("label", ("ice", "ice")),
        ("label", ("snow",)),
        ("span", ("sand", "sand")),
    ]
    assert actions[1].segment_ids == (w[1], w[2])  # in time order, as the run was
    assert dict(zip(actions[1].segment_ids, actions[1].event_ids, strict=True)) == dict(
        zip(run.segment_ids, run.event_ids, strict=True)
    )
    assert actions[3].span_id == span.span.span_id
    assert all(a.author == "ann" for a in actions)
    assert [a.labels for a in again.recent_actions("bob")] == [("snow",)]
    with pytest.raises(SessionError, match="only their own"):
        again.undo(actions[2], "bob")

    again.undo(actions[2], "ann")  # w0: snow -> gravel, ann's own earlier label
    assert current(root)[w[0]] == "gravel"
    assert again.queue.labels[w[0]] == "gravel"
    again.undo(actions[1], "ann")
    assert w[1] not in current(root) and w[2] not in current(root)
    assert current(root)[w[3]] == "snow"  # bob's label untouched

    third = session_of(root)  # a second restart: the undos are events, not forgotten
    assert [(a.kind, a.labels) for a in third.recent_actions("ann")] == [
        ("label", ("gravel",)),
        ("span", ("sand", "sand")),
    ]


def test_a_segment_another_author_relabelled_since_keeps_their_label(root: Path) -> None:
    first = session_of(root)
    w = windows(first)
    first.label([w[0], w[1]], "gravel", "ann")
    commit_events(first.store, [LabelEvent(w[1], "ice", "bob")])  # bob, on another server
    again = session_of(root)
    (mine,) = again.recent_actions("ann")
    done = again.undo(mine, "ann")
    assert done.segment_ids == (w[0],) and done.kept == (w[1],) and done.kept_by == ("bob",)
    assert w[0] not in current(root) and current(root)[w[1]] == "ice"
    assert again.recent_actions("ann") == []
    only = again.label([w[2]], "snow", "ann")
    commit_events(again.store, [LabelEvent(w[2], "sand", "bob")])
    nothing = again.undo(only, "ann")  # every segment relabelled since: nothing written
    assert nothing.event_ids == () and nothing.kept == (w[2],)
    assert current(root)[w[2]] == "sand"


def test_a_review_undone_reopens_the_disagreement(root: Path) -> None:
    first = session_of(root)
    w = windows(first)
    commit_events(first.store, [LabelEvent(w[0], "gravel", "ann"), LabelEvent(w[0], "ice", "bob")])
    first.refresh()
    review = first.settle([w[0]], "snow", "rev", note="settled in the label UI")
    assert review.kind == "review" and first.queue.label_origins[w[0]] == "review"
    assert disagreements(read_events(first.store)) == []
    again = session_of(root)
    (rebuilt,) = again.recent_actions("rev")
    assert (rebuilt.kind, rebuilt.event_ids) == ("review", review.event_ids)
    done = again.undo(rebuilt, "rev")
    events = read_events(again.store)
    undo_rows = events.filter(pc.is_in(events.column("event_id"), value_set=pa_ids(done)))
    assert undo_rows.column("origin").to_pylist() == ["review"]
    assert current(root)[w[0]] == "ice"  # bob's, the latest before the review
    (open_again,) = disagreements(events)
    assert open_again.segment_id == w[0] and open_again.review is None
    assert again.recent_actions("rev") == []


def test_a_label_its_author_undid_is_no_longer_theirs(root: Path) -> None:
    first = session_of(root)
    w = windows(first)
    commit_events(first.store, [LabelEvent(w[0], "ice", "bob"), LabelEvent(w[1], "ice", "bob")])
    first.refresh()
    action = first.label([w[0], w[1]], "gravel", "ann")
    events = read_events(first.store)
    assert people_labels(events)[w[0]] == {"ann": "gravel", "bob": "ice"}
    first.undo(action, "ann")  # puts back bob's ice, as an event by ann
    events = read_events(first.store)
    assert current(root)[w[0]] == "ice"
    assert people_labels(events)[w[0]] == {"bob": "ice"}  # ann labels it no more
    assert [p for p in agreement(events) if p.segments] == []


def pa_ids(action: object) -> object:
    import pyarrow as pa

    return pa.array(list(action.event_ids), pa.string())  # type: ignore[attr-defined]
