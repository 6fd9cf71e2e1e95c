"""Spans (tables/spans): a label over a time interval labels the segments inside it, with the
covered share as confidence; an undo puts back what was there; `dataset create --segments
spans` cuts windows from them; `store verify` names damaged span rows. On a real store."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from conftest import snapshot
from labelsupport import sample_store

from terrainlog.cli import main
from terrainlog.labels.events import LabelError, LabelEvent, append_events, current_labels
from terrainlog.labels.spans import (
    active_spans,
    label_span,
    plan_windows,
    read_spans,
    spans_table,
    undo_span,
    window_params,
    write_windows,
)
from terrainlog.store import Store
from terrainlog.store.verify import verify


@pytest.fixture
def root(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sample_store(tmp_path_factory, tmp_path)


def _log(store: Store, name: str) -> dict[str, Any]:
    (row,) = [r for r in store.logs_table().to_pylist() if r["name"] == name]
    return dict(row)


def _windows(store: Store, log_id: str) -> list[dict[str, Any]]:
    rows = store.segments_table().to_pylist()
    mine = [r for r in rows if r["log_id"] == log_id and r["kind"] == "window"]
    return sorted(mine, key=lambda r: r["start_index"])


def _labels(store: Store) -> dict[str, str]:
    return {r["segment_id"]: r["label"] for r in current_labels(store).to_pylist()}


def test_a_span_labels_the_segments_it_covers_and_an_undo_puts_them_back(root: Path) -> None:
    store = Store.open(root)
    snow = _log(store, "SNOW/00")  # 100 Hz; windows of 256 samples every 128
    windows = _windows(store, snow["log_id"])
    before = _labels(store)
    action = label_span(store, snow["log_id"], 2.0, 8.0, "gravel", "ana")  # samples 200..800
    covered = {
        w["segment_id"]: (min(800, w["end_index"]) - max(200, w["start_index"])) / 256
        for w in windows
    }
    expected = {s: share for s, share in covered.items() if share >= 0.5}
    assert dict(zip(action.segment_ids, action.overlaps, strict=True)) == pytest.approx(expected)
    assert 0.5 <= min(action.overlaps) < 1.0 and max(action.overlaps) == 1.0
    assert action.before == tuple(before[s] for s in action.segment_ids)
    span = action.span
    assert (span.start_index, span.end_index, span.label, span.kind) == (
        200,
        800,
        "gravel",
        "window",
    )
    assert span.start_ns == snow["start_ns"] + 2_000_000_000
    assert span.end_ns == snow["start_ns"] + 7_990_000_000  # the last sample's time
    now = _labels(store)
    assert all(now[s] == "gravel" for s in action.segment_ids)
    events = {r["segment_id"]: r for r in current_labels(store).to_pylist()}
    assert {s: events[s]["confidence"] for s in action.segment_ids} == pytest.approx(expected)
    assert all(events[s]["note"] == f"span {span.span_id}" for s in action.segment_ids)
    assert [s.span_id for s in active_spans(store)] == [span.span_id]

    # ben relabels one of them; the undo leaves his and puts back the others
    mine = action.segment_ids[1]
    append_events(store, [LabelEvent(mine, "ice", "ben")])
    undo = undo_span(store, span.span_id, "cara")
    assert undo.kept == (mine,)
    assert set(undo.segment_ids) == set(action.segment_ids) - {mine}
    after = _labels(store)
    assert after[mine] == "ice"
    assert all(after[s] == before[s] for s in undo.segment_ids)
    assert active_spans(store) == []
    rows = read_spans(store)
    assert [(r.undoes, r.author) for r in rows] == [(None, "ana"), (span.span_id, "cara")]
    with pytest.raises(LabelError, match="undone already"):
        undo_span(store, span.span_id, "cara")
    with pytest.raises(LabelError, match="is the undo of span"):
        undo_span(store, rows[1].span_id, "cara")
    assert verify(store, deep=False) == []


def test_a_bad_span_writes_nothing(root: Path) -> None:
    store = Store.open(root)
    ice = _log(store, "ICE/11")["log_id"]
    before = snapshot(root / "tables")
    cases = [
        ((ice, 0.0, 30.0, "gravel", "ana"), {}, "is not an interval inside the log"),
        ((ice, 3.0, 1.0, "gravel", "ana"), {}, "is not an interval inside the log"),
        ((ice, 1.0, 3.0, "lava", "ana"), {}, "'lava' is not in the taxonomy"),
        ((ice, 1.0, 3.0, "gravel", "ana"), {"origin": "robot"}, "origin 'robot'"),
        ((ice, 1.0, 3.0, "gravel", " "), {}, "author is missing"),
        ((ice, 1.0, 3.0, "gravel", "ana"), {"kind": "leg"}, "segment kind 'leg'"),
        ((ice, 1.0, 3.0, "gravel", "ana"), {"min_overlap": 0.0}, "min_overlap 0"),
        (("nope", 1.0, 3.0, "gravel", "ana"), {}, "no log 'nope'"),
    ]
    for args, options, message in cases:
        with pytest.raises(LabelError, match=message):
            label_span(store, *args, **options)
    with pytest.raises(LabelError, match="no span 'x'"):
        undo_span(store, "x", "ana")
    assert snapshot(root / "tables") == before
    assert not spans_table(store).exists()


def test_windows_cut_from_spans_follow_them(root: Path) -> None:
    store = Store.open(root)
    snow = _log(store, "SNOW/00")["log_id"]
    first = label_span(store, snow, 0.0, 10.0, "gravel", "ana")  # samples 0..1000
    label_span(store, snow, 6.0, 12.0, "ice", "ben")  # later: wins over 600..1200
    plan = plan_windows(store, 200)
    # the grid of 200 samples: gravel 0..600 holds 3 windows, ice 600..1200 holds 3
    assert [(r["start_index"], r["end_index"]) for r in plan.segments] == [
        (0, 200), (200, 400), (400, 600), (600, 800), (800, 1000), (1000, 1200),
    ]  # fmt: skip
    assert {r["params"] for r in plan.segments} == {window_params(200)}
    labels = {e["segment_id"]: (e["label"], e["author"]) for e in plan.events}
    assert sorted(labels.values()) == [("gravel", "ana")] * 3 + [("ice", "ben")] * 3
    write_windows(store, plan)
    assert plan_windows(store, 200).empty  # cut again: nothing to add
    cut = {r["start_index"]: r["segment_id"] for r in plan.segments}
    # a person's label on a cut window stands; undoing ben's span relabels the spans' own
    append_events(store, [LabelEvent(cut[1000], "mud", "cara")])
    undo_span(store, store_span(store, "ben"), "ben")
    replan = plan_windows(store, 200)
    assert replan.segments == []
    assert sorted((e["segment_id"], e["label"]) for e in replan.events) == sorted(
        [(cut[600], "gravel"), (cut[800], "gravel")]
    )
    write_windows(store, replan)
    now = _labels(store)
    assert [now[cut[i]] for i in (0, 200, 400, 600, 800, 1000)] == ["gravel"] * 5 + ["mud"]
    # a later span of patches over 0..3 s: the window inside it follows, the one across its
    # edge lies wholly inside no span's stretch now and is cleared
    label_span(store, snow, 0.0, 3.0, "ice", "dan", kind="patch")
    moved = plan_windows(store, 200)
    assert sorted((e["segment_id"], e["label"], e["author"]) for e in moved.events) == sorted(
        [(cut[0], "ice", "dan"), (cut[200], None, "ana")]
    )
    write_windows(store, moved)
    # undoing ana's span also takes back the windows her span labelled
    undo = undo_span(store, first.span.span_id, "ana")
    assert {cut[400], cut[600], cut[800]} <= set(undo.segment_ids)
    now = _labels(store)
    assert [now.get(cut[i]) for i in (0, 200, 400, 600, 800, 1000)] == [
        "ice", None, None, None, None, "mud",
    ]  # fmt: skip
    assert verify(store, deep=False) == []


def store_span(store: Store, author: str) -> str:
    (span,) = [s for s in active_spans(store) if s.author == author]
    return span.span_id


def test_dataset_create_cuts_windows_from_spans(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store.open(root)
    s = ["--store", str(root), "--no-progress"]
    create = ["dataset", "create", "sp", "--segments", "spans", "--channels", "wheels"]
    assert main([*create, "--length", "100", *s]) == 1
    assert "no spans to cut windows from" in capsys.readouterr().err
    for name, label in (("SNOW/00", "snow"), ("ICE/11", "ice"), ("ASPHALT/02", "asphalt")):
        label_span(store, _log(store, name)["log_id"], 1.0, 7.0, label, "ana")
    before = snapshot(root / "tables")
    assert main([*create, *s]) == 1  # no --length: nothing written
    assert "give --length" in capsys.readouterr().err
    assert main([*create, "--length", "100", "--folds", "5", *s]) == 1  # 3 runs, 5 folds
    assert "3 groups cannot fill 5 folds" in capsys.readouterr().err
    assert snapshot(root / "tables") == before
    assert main([*create, "--length", "100", "--folds", "3", "--json", *s]) == 0
    version = json.loads(capsys.readouterr().out)
    assert version["kind"] == "window"
    assert version["filters"][:2] == ["param.from == spans", "param.length == 100"]
    assert version["label_counts"] == [
        {"label": "asphalt", "count": 6}, {"label": "ice", "count": 6},
        {"label": "snow", "count": 6},
    ]  # fmt: skip
    assert main(["dataset", "show", "sp@1", "--verify", "--store", str(root)]) == 0
    assert "the recorded hash" in capsys.readouterr().out
    from terrainlog.datasets import load_dataset

    data = load_dataset(store, "sp@1", arrays_cache=False)
    assert data.X.shape[0] == 18 and data.X.shape[2] == 100
    assert set(data.segments.column("start_index").to_pylist()) == {100, 200, 300, 400, 500, 600}


def test_verify_names_damaged_span_rows(root: Path) -> None:
    store = Store.open(root)
    ice = _log(store, "ICE/11")
    good = label_span(store, ice["log_id"], 1.0, 5.0, "gravel", "ana").span
    assert verify(store, deep=False) == []
    bad = [
        {**good.row(), "span_id": "orphan", "log_id": "0000000000000000", "event_ids": []},
        {**good.row(), "span_id": "outside", "end_index": ice["sample_count"] + 5, "event_ids": []},
        {**good.row(), "span_id": "undo", "undoes": "never-was", "event_ids": []},
        {**good.row(), "span_id": "lost", "event_ids": ["0123456789abcdef"]},
        {**good.row(), "event_ids": []},  # the good span's id again
    ]
    spans_table(store).append(bad, "damage for the test")
    faults = {(f.code, f.message) for f in verify(store, deep=False)}
    assert faults == {
        ("span-orphan", "span orphan points at no log (0000000000000000)"),
        (
            "span-outside",
            f"span outside [100, {ice['sample_count'] + 5}) lies outside its log of "
            f"{ice['sample_count']} samples",
        ),
        ("span-orphan", "span undo undoes no span (never-was)"),
        (
            "span-label-missing",
            "spans: 1 label events they name are not in the labels table (first: event "
            "0123456789abcdef of span lost)",
        ),
        ("span-duplicate", "spans: 1 duplicate span ids"),
    }


def test_verify_names_a_damaged_spans_table(root: Path) -> None:
    store = Store.open(root)
    label_span(store, _log(store, "ICE/11")["log_id"], 1.0, 5.0, "gravel", "ana")
    (data,) = (root / "tables" / "spans").glob("*.parquet")
    data.unlink()
    faults = verify(Store(root), deep=False)
    assert [(f.code, Path(str(f.path)).name) for f in faults] == [("table-file-missing", data.name)]


@pytest.mark.parametrize("when", ["before", "after"])
def test_a_kill_leaves_the_span_whole_or_absent(root: Path, when: str) -> None:
    store = Store.open(root)
    log_id = _log(store, "SNOW/00")["log_id"]
    events_before = store.labels.read().num_rows
    killer = Path(__file__).with_name("span_killer.py")
    done = subprocess.run(
        [sys.executable, str(killer), str(root), log_id, when], capture_output=True, check=False
    )
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    assert list((root / "journal").glob("*.json")), "the kill left its journal"
    reopened = Store.open(root)  # recovery: back (before) or forward (after)
    assert not list((root / "journal").glob("*.json"))
    notes = [n or "" for n in reopened.labels.read().column("note").to_pylist()]
    by_span = [n for n in notes if n.startswith("span ")]
    spans = read_spans(reopened) if spans_table(reopened).exists() else []
    if when == "before":
        assert spans == [] and by_span == []
        assert reopened.labels.read().num_rows == events_before
    else:
        (span,) = spans
        assert len(by_span) == len(span.event_ids) == 6  # windows of 100..800 by half or more
        assert set(by_span) == {f"span {span.span_id}"}
    assert verify(reopened, deep=False) == []
