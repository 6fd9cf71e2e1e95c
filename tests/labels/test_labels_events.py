"""Label events on a real store: resolution, clearing, validation, retries."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import pyarrow.compute as pc
import pytest
from deltalake.exceptions import CommitFailedError
from labelsupport import sample_store, segment_ids
from taxonomy_messages import attribute_outside, label_outside

import terrainlog.labels
from terrainlog.labels import (
    LabelError,
    LabelEvent,
    append_events,
    current_labels,
    label_counts,
    label_history,
    read_events,
)
from terrainlog.labels import events as events_module
from terrainlog.store import Store


@pytest.fixture
def store(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Store:
    return Store.open(sample_store(tmp_path_factory, tmp_path))


def current_of(store: Store, segment: str, rule: str = "latest") -> str | None:
    table = current_labels(store, rule)
    rows = table.filter(pc.equal(table.column("segment_id"), segment)).to_pylist()
    return rows[0]["label"] if rows else None


def test_ingest_left_source_labels_that_resolve(store: Store) -> None:
    current = current_labels(store)
    assert dict(label_counts(current)) == {
        "asphalt": 491,
        "snow": 365,
        "flooring": 76,
        "sandy_loam": 14,
        "ice": 13,
    }
    assert set(current.column("origin").to_pylist()) == {"source"}
    assert dict(label_counts(current, "class")) == {
        "high_friction": 567,
        "deformable": 365,
        "granular": 14,
        "low_friction": 13,
    }


def test_human_label_overrides_source_and_clearing_keeps_history(store: Store) -> None:
    seg = next(r["segment_id"] for r in current_labels(store).to_pylist())
    source = current_of(store, seg)
    append_events(store, [LabelEvent(seg, "gravel", "ana", confidence=0.8)])
    assert current_of(store, seg) == "gravel"
    append_events(store, [LabelEvent(seg, None, "ben", note="cannot tell")])
    assert current_of(store, seg) is None
    history = label_history(store, seg).to_pylist()
    assert [(e["label"], e["author"], e["origin"]) for e in history] == [
        (source, "source", "source"),
        ("gravel", "ana", "human"),
        (None, "ben", "human"),
    ]
    assert history[-1]["note"] == "cannot tell"


def test_model_events_count_only_under_rule_any(store: Store) -> None:
    seg = segment_ids(store.root)[0]
    append_events(store, [LabelEvent(seg, "mud", "net", origin="model:run-7", confidence=0.6)])
    assert current_of(store, seg, "any") == "mud"
    assert current_of(store, seg, "latest") != "mud"
    assert current_of(store, seg, "human") is None


def test_events_of_one_append_keep_their_order(store: Store) -> None:
    seg = segment_ids(store.root)[1]
    batch = [LabelEvent(seg, "sand", "ana"), LabelEvent(seg, None, "ana")]
    done = append_events(store, batch)
    assert len(done.event_ids) == 2 and done.attempts == 1
    assert current_of(store, seg) is None
    times = label_history(store, seg).column("time").to_pylist()
    assert times == sorted(times) and len(set(times)) == len(times)


def test_attributes_are_stored_as_json(store: Store) -> None:
    seg = segment_ids(store.root)[2]
    append_events(store, [LabelEvent(seg, "snow", "ana", attributes={"softness": 0.7})])
    row = label_history(store, seg).to_pylist()[-1]
    assert json.loads(row["attributes"]) == {"softness": 0.7}


def test_explicit_time_and_event_id_are_kept(store: Store) -> None:
    seg = segment_ids(store.root)[3]
    when = datetime(2025, 6, 1, 12, 0, tzinfo=UTC)
    append_events(store, [LabelEvent(seg, "ice", "ana", time=when, event_id="e-1")])
    row = label_history(store, seg).to_pylist()[-1]
    assert (row["event_id"], row["time"]) == ("e-1", when)
    with pytest.raises(LabelError) as info:
        append_events(store, [LabelEvent(seg, "ice", "ana", event_id="e-1")])
    assert info.value.problems == ["event 1: event id 'e-1' is already taken"]


def test_invalid_events_append_nothing_and_name_every_problem(store: Store) -> None:
    seg = segment_ids(store.root)[0]
    before = store.labels.version()
    bad = [
        LabelEvent(seg, "snow", "ana"),
        LabelEvent("abc", "lava", "ana", confidence=1.5),
        LabelEvent(seg, "snow", "", origin="robot", attributes={"softness": 2.0, "hue": 1.0}),
        LabelEvent(seg, "ice", "ana", origin="model:", time=datetime(2025, 1, 1)),
        LabelEvent(seg, None, "ana", attributes={"softness": 0.1}),
    ]
    with pytest.raises(LabelError) as info:
        append_events(store, bad)
    assert store.labels.version() == before
    assert info.value.headline == "invalid label events; nothing appended"
    assert info.value.problems == [
        "event 2: no segment 'abc' in the store",
        f"event 2: {label_outside(store.root, 'lava')}",
        "event 2: confidence 1.5 outside [0, 1]",
        "event 3: attribute softness 2 outside [0, 1]",
        f"event 3: {attribute_outside(store.root, 'hue')}",
        "event 3: author is missing",
        "event 3: origin 'robot' is not source, human, review or model:<run id>",
        "event 4: origin 'model:' is not source, human, review or model:<run id>",
        "event 4: time datetime.datetime(2025, 1, 1, 0, 0) is not a datetime with a timezone",
        "event 5: a clear event (no label) carries no attributes",
    ]
    assert str(info.value).startswith("invalid label events; nothing appended\n  event 2: no")


def test_one_problem_of_many_events_is_listed_once(store: Store) -> None:
    segs = segment_ids(store.root)[:6]
    with pytest.raises(LabelError) as info:
        append_events(store, [LabelEvent(s, "lava", "ana") for s in segs], names=segs)
    names = f"{segs[0]}, {segs[1]}, {segs[2]} and 3 more"
    assert info.value.problems == [f"{names}: {label_outside(store.root, 'lava')}"]


def test_lost_commit_races_are_retried(store: Store, monkeypatch: pytest.MonkeyPatch) -> None:
    real = events_module._write
    lost = iter([True, True])

    def racing(*args: object) -> None:
        if next(lost, False):
            raise CommitFailedError("Failed to commit transaction: 15")
        real(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(events_module, "_write", racing)
    monkeypatch.setattr(events_module, "BACKOFF_S", 0.001)
    seg = segment_ids(store.root)[4]
    done = append_events(store, [LabelEvent(seg, "grass", "ana")])
    assert done.attempts == 3
    assert read_events(store).column("event_id").to_pylist().count(done.event_ids[0]) == 1


def test_retries_are_bounded(store: Store, monkeypatch: pytest.MonkeyPatch) -> None:
    def always_lost(*_: object) -> None:
        raise CommitFailedError("Failed to commit transaction: 15")

    monkeypatch.setattr(events_module, "_write", always_lost)
    monkeypatch.setattr(events_module, "BACKOFF_S", 0.001)
    with pytest.raises(LabelError) as info:
        append_events(store, [LabelEvent(segment_ids(store.root)[4], "grass", "ana")])
    assert str(info.value) == (
        f"{store.labels.path}: 1 label events not appended: all {events_module.MAX_ATTEMPTS} "
        "commits lost to concurrent writers (Failed to commit transaction: 15)"
    )


def test_first_label_event_writes_the_default_taxonomy(store: Store) -> None:
    from terrainlog.labels.taxonomy import BUILTIN_TAXONOMY

    path = store.root / "taxonomy.yaml"
    assert not path.exists()
    append_events(store, [LabelEvent(segment_ids(store.root)[0], "ice", "ana")])
    assert path.read_text() == BUILTIN_TAXONOMY.read_text()


def test_every_exported_name_resolves() -> None:
    for name in terrainlog.labels.__all__:
        assert getattr(terrainlog.labels, name) is not None
    with pytest.raises(AttributeError):
        _ = terrainlog.labels.nothing_here  # type: ignore[attr-defined]


def test_the_command_line_loads_without_pyarrow() -> None:
    code = (
        "import sys, terrainlog.cli; "
        "print(sorted(m for m in ('pyarrow', 'deltalake') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "[]"


def test_the_first_event_of_a_store_without_labels_creates_the_table(store: Store) -> None:
    seg = segment_ids(store.root)[0]
    append_events(store, [LabelEvent(seg, "ice", "ana")])
    shutil.rmtree(store.labels.path)
    done = append_events(store, [LabelEvent(seg, "snow", "ana")])
    assert read_events(store).column("event_id").to_pylist() == done.event_ids
    assert current_of(store, seg) == "snow"
