"""The labelling UI in a real browser: Debian's chromium driven by Playwright.

Each test runs `terrainlog label` (a real process, or in-process where the test must steer
the camera) on a copy of a small store made from a simulated hexapod log, and checks what
the page did against the store's labels table.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import (
    LabelServer,
    blur,
    browser,
    choose,
    input_in_row,
    open_ui,
    press,
    screenshot,
    wait_ready,
    wait_saved,
)
from ui_support import BROWSER_TEST, segment_info, shown_segment, simulated_store, wait_for

from terrainlog.labels.events import read_events
from terrainlog.store import Store

pytestmark = BROWSER_TEST


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_store(tmp_path_factory, "ui-sim")


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "store"
    shutil.copytree(base_store, copy)
    return copy


def human_events(root: Path) -> list[dict[str, object]]:
    events = read_events(Store.open(root))
    human = events.filter(pc.equal(events.column("origin"), "human"))
    return human.sort_by([("time", "ascending"), ("event_id", "ascending")]).to_pylist()


def label_line(page) -> str:  # type: ignore[no-untyped-def]
    return next(line for line in segment_info(page).splitlines() if line.startswith("label:"))


def test_label_by_hotkey_and_by_button_lands_in_the_store(store: Path) -> None:
    with LabelServer(store, "--segments", "patch") as server, browser() as chromium:
        page = open_ui(chromium, server.url, author="ann", height=1300)
        first = shown_segment(page)
        press(page, "1")  # the taxonomy's first terrain: asphalt
        assert wait_saved(page, "asphalt").endswith("(1 event in the store)")
        second = shown_segment(page)
        assert second != first  # label and next moved on
        time.sleep(1.0)  # the whole-log strip is drawn after the segment
        screenshot(page, "label-ui-main")
        page.get_by_role("button", name="ice [3]").click()
        wait_saved(page, "ice")
    events = {e["segment_id"]: e for e in human_events(store)}
    assert events[first]["label"] == "asphalt" and events[first]["author"] == "ann"
    assert events[second]["label"] == "ice" and events[second]["author"] == "ann"
    assert len(events) == 2


def progress(page) -> str:  # type: ignore[no-untyped-def]
    return str(page.locator("text=/ labelled/").first.inner_text())


def test_two_browsers_see_each_others_labels_and_lose_none(store: Path) -> None:
    with LabelServer(store, "--segments", "patch") as server, browser() as chromium:
        ann = open_ui(chromium, server.url, author="ann")
        bob = open_ui(chromium, server.url, author="bob")
        input_in_row(bob, "Label and next").uncheck()
        blur(bob)
        labelled = set()
        for _ in range(3):
            wait_ready(ann)  # the segment the last key moved on to is drawn (and shown)
            labelled.add(shown_segment(ann))
            press(ann, "3")  # ice, then the next segment
            wait_saved(ann, "ice")
            before = shown_segment(bob)
            bob.get_by_role("button", name="Previous [P]").click()  # back from the queue's end
            wait_for(lambda b=before: shown_segment(bob) != b, what="bob's previous segment")
            labelled.add(shown_segment(bob))
            press(bob, "6")  # mud
            wait_saved(bob, "mud")
        assert len(labelled) == 6  # six different segments
        for page in (ann, bob):  # each sees the other's labels in its counts
            wait_for(
                lambda p=page: "ice 3" in progress(p) and "mud 3" in progress(p),
                timeout_s=30,  # 5 s was tight for a loaded machine
                what="counts",
            )
    events = human_events(store)
    assert (
        sorted((e["author"], e["label"]) for e in events)
        == [("ann", "ice")] * 3 + [("bob", "mud")] * 3
    )
    assert {e["segment_id"] for e in events} == labelled


def test_a_label_shown_as_saved_survives_a_killed_server(store: Path) -> None:
    server = LabelServer(store, "--segments", "patch").start()
    try:
        with browser() as chromium:
            page = open_ui(chromium, server.url, author="ann")
            segment = shown_segment(page)
            press(page, "6")
            wait_saved(page)
            server.kill()
    finally:
        server.stop()
    with LabelServer(store, "--segments", "patch") as again, browser() as chromium:
        page = open_ui(chromium, again.url)
        choose(page, "Show", "labelled")
        wait_for(
            lambda: shown_segment(page) == segment, what="the saved segment listed as labelled"
        )
        assert "by ann" in label_line(page)
    assert [e["segment_id"] for e in human_events(store)] == [segment]


def test_undo_is_an_event_that_restores_the_label(store: Path) -> None:
    with LabelServer(store, "--segments", "patch") as server, browser() as chromium:
        page = open_ui(chromium, server.url, author="ann")
        input_in_row(page, "Label and next").uncheck()
        blur(page)
        segment = shown_segment(page)
        before = label_line(page)
        press(page, "4")
        wait_saved(page)
        page.get_by_role("button", name="Undo [U]").click()
        wait_saved(page, "undo")
        wait_for(lambda: label_line(page) == before, what="label restored")
    events = [e for e in human_events(store) if e["segment_id"] == segment]
    assert len(events) == 2 and events[1]["note"].startswith("undo of")


CAMERA = """() => { const m = window.__viserMutable;
  return m && m.camera ? m.camera.matrixWorld.elements.map(v => v.toFixed(4)).join() : ''; }"""


def camera_at_rest(page: Any, before: str) -> bool:
    """Whether the page's camera has moved from `before` and stays where it is now."""
    now = page.evaluate(CAMERA)
    time.sleep(0.5)
    return bool(now) and now != before and page.evaluate(CAMERA) == now


def test_clicking_a_path_marker_opens_its_segment(store: Path) -> None:
    from terrainlog.label_ui.app import LabelApp, wait_for_clients
    from terrainlog.label_ui.queue import SegmentQueue
    from terrainlog.label_ui.session import LabelSession
    from terrainlog.label_ui.views import LogViews

    opened = Store.open(store)
    app = LabelApp(
        LabelSession(opened, SegmentQueue.open(opened, kind="patch")),
        LogViews(opened),
        port=0,
        author="ann",
    )
    try:
        with browser() as chromium:
            page = open_ui(chromium, app.url)
            (view,) = wait_for_clients(app, 1)
            shown = view.current
            assert shown is not None
            target = next(s for s in view.path_panel.markers if s != shown)
            row = app.queue.row(target)
            x, y = app.views.path(row.log_id).at((row.start_index + row.end_index) / 2)
            before = page.evaluate(CAMERA)
            view.client.camera.position = (x, y - 0.01, 0.6)  # straight down onto the marker
            view.client.camera.look_at = (x, y, 0.0)
            wait_for(  # a click before the camera reached the page lands elsewhere
                lambda: camera_at_rest(page, before), timeout_s=30, what="the camera moved"
            )
            canvas = page.locator("canvas").first.bounding_box()
            page.mouse.click(
                canvas["x"] + canvas["width"] / 2, canvas["y"] + canvas["height"] / 2, delay=50
            )
            wait_for(
                lambda: shown_segment(page) == target, what="the clicked marker's segment open"
            )
            assert view.current == target
            screenshot(page, "label-ui-marker")
    finally:
        app.stop()


def test_contact_boundaries_move_into_a_corrected_segment(store: Path) -> None:
    with LabelServer(store, "--segments", "contact") as server, browser() as chromium:
        page = open_ui(chromium, server.url, author="ann")
        input_in_row(page, "Label and next").uncheck()
        blur(page)
        old = shown_segment(page)
        press(page, "1")
        wait_saved(page, "asphalt")
        press(page, "a")  # accept
        wait_saved(page, "accept")
        handle = page.locator(".multi-slider-thumb").first
        handle.scroll_into_view_if_needed()
        thumb = handle.bounding_box()
        x, y = thumb["x"] + thumb["width"] / 2, thumb["y"] + thumb["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 25, y, steps=5)  # the start moves later
        page.mouse.up()
        # the server's readout says the start moved once the slider's value reached it (a
        # fixed 0.5 s wait could save the old boundaries on a loaded machine)
        page.locator("text=/moved: start \\+/").first.wait_for(timeout=20_000)
        page.get_by_role("button", name="Save boundaries").click()
        wait_saved(page, "correct")
        new = shown_segment(page)
        assert new != old
    segments = Store.open(store).segments_table().to_pylist()
    by_id = {s["segment_id"]: s for s in segments}
    assert by_id[new]["start_index"] > by_id[old]["start_index"]
    assert by_id[new]["end_index"] == by_id[old]["end_index"]
    assert by_id[new]["params"] == by_id[old]["params"]
    latest = {e["segment_id"]: e for e in human_events(store)}
    assert latest[new]["label"] == "asphalt"
    assert latest[old]["label"] is None and latest[old]["note"].startswith("replaced by")
