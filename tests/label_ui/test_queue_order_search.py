"""The queue's order for segments a robot stood still through, its search, the whole-log
strip's mark and the colour of a model's suggestion; on BorealTC's real MIXED run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ingest_cli

from terrainlog.label_ui.app import suggestion_colour
from terrainlog.label_ui.page import script_html
from terrainlog.label_ui.queue import QueueFilter, SegmentQueue
from terrainlog.label_ui.views import strip_span
from terrainlog.labels.events import LabelEvent, commit_events
from terrainlog.store import Store

MIXED = Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc" / "MIXED"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    root = tmp_path_factory.mktemp("ui-mixed") / "store"
    assert ingest_cli(str(MIXED), "--profile", "husky-borealtc", "--store", str(root)) == 0
    return Store.open(root)


def seconds(queue: SegmentQueue, segment_id: str) -> float:
    row = queue.row(segment_id)
    return (row.end_ns - row.start_ns) / 1e9


def test_a_patch_the_robot_stood_still_through_comes_after_the_other_unlabelled(
    store: Store,
) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    by_time = queue.ordered(QueueFilter(order="by log"))
    first = by_time[0]  # the run starts standing: 0.3 m in over 40 s
    assert seconds(queue, first) > 40
    ids = queue.ordered(QueueFilter())
    unlabelled = [s for s in ids if s not in queue.labels]
    moving = [s for s in unlabelled if s not in queue.standing]
    assert ids[: len(moving)] == moving  # every moving unlabelled patch first
    assert first in unlabelled[len(moving) :]
    median = float(np.median([seconds(queue, s) for s in by_time]))
    assert all(seconds(queue, s) > 5 * median for s in unlabelled[len(moving) :])
    assert max(seconds(queue, s) for s in moving) <= 5 * median


def test_search_by_id_prefix_label_and_log(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    target = queue.rows[17].segment_id
    assert queue.search(target[:6])[0] == target
    assert all(s.startswith(target[:6]) for s in queue.search(target[:6]))
    assert queue.search("  ") == []
    labelled = {s: lb for s, lb in queue.labels.items() if lb}
    terrain = sorted(set(labelled.values()))[0]
    found = queue.search(terrain.upper(), limit=None)
    assert found and all(
        queue.labels.get(s) == terrain or queue.row(s).source_label == terrain for s in found
    )
    assert len(queue.search("mixed", limit=None)) == len(queue)  # the log's name
    view = queue.ordered(QueueFilter())
    assert queue.search("mixed", first=view[5:8], limit=3) == view[5:8]  # a view's order leads


def test_search_finds_the_models_suggestion(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    target = queue.rows[3].segment_id
    event = LabelEvent(target, "lava", "model:r1", origin="model:r1", confidence=0.4)
    commit_events(store, [event])
    queue.refresh_labels(store)
    assert queue.search("lava") == [target]


def test_a_short_segment_keeps_a_visible_mark_on_a_long_strip() -> None:
    low, high = strip_span(90.0, 90.6, min_width=0.008 * 180)  # a 0.6 s contact, 3 min log
    assert high - low == pytest.approx(0.008 * 180)  # 8 px of a 1000 px strip
    assert low < 90.0 and high > 90.6 and (low + high) / 2 == pytest.approx(90.3)
    assert strip_span(10.0, 40.0, min_width=1.44) == (10.0, 40.0)  # wide enough: as it is


def test_a_suggestion_is_paler_the_less_sure_the_model_is() -> None:
    ice = (31, 119, 180)
    sure, unsure = suggestion_colour(ice, 0.95), suggestion_colour(ice, 0.1)
    assert sum(unsure) > sum(sure) > sum(ice)  # towards white as confidence falls
    assert suggestion_colour(ice, float("nan")) == suggestion_colour(ice, 0.5)


def test_the_page_script_survives_being_sent_as_one_line() -> None:
    sent = script_html()
    assert "\n" not in sent
    assert "//" not in sent.replace("data:,", "")  # a line comment would end the script there
