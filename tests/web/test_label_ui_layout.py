"""The page at 1600x1000 in a real chromium: every plot row of a 10-signal log in view (one
stacked plot sharing the x axis), the 3D path collapsed or widened and remembered by the
browser, keyboard focus back on the page after a dropdown or a checkbox, the "people
disagree" line in view while the controls scroll, and on a new page (a reload, a restart)
the author's last save instead of only "Nothing saved yet"."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from harness import input_in_row, wait_ready, wait_saved
from ui_support import BROWSER_TEST, one_page, only_view, serving, ten_signal_store, wait_for

from terrainlog.label_ui.app import ClientView, LabelApp
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.labels.events import LabelEvent, commit_events
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ten_signal_store(tmp_path_factory, "ui-layout")


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    with serving(store, kind="window") as running:
        yield running


@pytest.fixture(scope="module")
def page(app: LabelApp, chromium: Any) -> Iterator[Any]:
    with one_page(app, chromium, author="lee") as opened:
        yield opened


@pytest.fixture
def view(app: LabelApp, page: Any) -> ClientView:
    return only_view(app, page)


ROWS = """() => {
  const s = document.getElementById('tl-sync');
  const reg = (window.__viserTestpoints || {}).uplots || {};
  const ids = s ? s.dataset.plots.split(',') : [];
  if (!ids.length || ids.some(id => !reg[id] || !reg[id].chart)) return null;
  return {
    vw: innerWidth, vh: innerHeight, scroll: [scrollX, scrollY],
    rows: s.dataset.plots.split(',').map(id => {
      const c = reg[id].chart, r = c.root.getBoundingClientRect();
      return {top: r.top, bottom: r.bottom, left: r.left, right: r.right,
              x: c.axes[0].label || null, plot: c.bbox.height};
    }),
  };
}"""


READY = "() => window.__tl.drawn === window.__tl.gen && !window.__tl.pending"


def test_every_plot_of_a_ten_signal_log_is_in_view(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    with view.lock:  # every channel plotted, as a labeller ticking them all
        for channel, box in view.signals_panel.channel_boxes.items():
            box.value = True
            view.signals_panel.shown_channels[channel] = True
        view.step(1)
    layout = wait_for(
        lambda: (
            (rows := page.evaluate(ROWS))
            and len(rows["rows"]) == 10
            and page.evaluate(READY)
            and rows
        ),
        what="ten plot rows drawn",
    )
    assert layout["vw"] == 1600 and layout["vh"] == 1000
    for row in layout["rows"]:  # fully inside the window, nothing to scroll to
        assert 0 <= row["top"] < row["bottom"] <= layout["vh"], layout
        assert 0 <= row["left"] < row["right"] <= layout["vw"], layout
        assert row["plot"] > 0, layout
    stacked = sorted(layout["rows"], key=lambda r: r["top"])
    assert all(a["bottom"] <= b["top"] for a, b in itertools.pairwise(stacked)), layout
    last = max(layout["rows"], key=lambda r: r["top"])
    assert [r["x"] for r in layout["rows"] if r["x"]] == [last["x"]], layout  # one x title
    assert last["x"] == "s since the log's start", layout


CANVAS = """() => {
  const c = document.querySelector('canvas');
  return c ? c.getBoundingClientRect().width : -1;
}"""


def test_after_a_reload_the_path_mode_and_the_authors_last_save_come_back(
    app: LabelApp, page: Any, store: Path
) -> None:
    normal = float(page.evaluate(CANVAS))
    page.locator("[data-tl-path=wide]").click()
    wait_for(lambda: page.evaluate(CANVAS) > normal + 200, what="a wider path")
    page.locator("[data-tl-path=collapsed]").click()
    wait_for(lambda: page.evaluate(CANVAS) < normal - 50, what="a collapsed path")
    collapsed = float(page.evaluate(CANVAS))
    segment = app.queue.rows[3].segment_id
    commit_events(Store.open(store), [LabelEvent(segment, "gravel", "lee")])  # lee, elsewhere
    restarted = SegmentQueue.open(Store.open(store), kind="window")  # as a restart reads it
    assert (restarted.last_said("lee") or ("", ""))[:2] == (segment, "gravel")
    wait_for(lambda: app.queue.last_said("lee"), what="the running server's poll read it")
    page.reload()  # the same browser, a new page with no history of its own
    page.get_by_role("button", name="Next [N]").wait_for(timeout=60_000)
    wait_ready(page, timeout_s=60)
    wait_for(lambda: abs(page.evaluate(CANVAS) - collapsed) < 20, what="collapsed again")
    assert page.evaluate("() => localStorage.getItem('tl-path')") == "collapsed"
    status = page.locator("text=/Last saved by lee/").first
    status.wait_for(timeout=20_000)
    assert f"labelled gravel {segment}" in status.inner_text()  # not only "Nothing saved"
    page.locator("[data-tl-path=normal]").click()
    wait_for(lambda: abs(page.evaluate(CANVAS) - normal) < 20, what="back to normal")


FOCUSED = "() => document.activeElement ? document.activeElement.tagName : ''"


def test_after_a_dropdown_or_a_checkbox_the_next_key_labels(app: LabelApp, page: Any) -> None:
    wait_for(lambda: input_in_row(page, "Author").input_value() == "lee", what="the author")
    input_in_row(page, "Order").click()  # a labeller's mouse, no blur of the test's own
    page.get_by_role("option", name="by log", exact=True).click()
    wait_for(lambda: page.evaluate(FOCUSED) != "INPUT", what="focus back on the page")
    wait_ready(page)
    page.keyboard.press("2")
    wait_saved(page, "flooring")
    box = input_in_row(page, "Label and next")
    box.click()  # a checkbox: unticked, and the keys go on working
    wait_for(lambda: page.evaluate(FOCUSED) != "INPUT", what="focus back after the checkbox")
    wait_ready(page)
    page.keyboard.press("3")
    wait_saved(page, "ice")
    box.click()


CONTROLS_TO_BOTTOM = """() => {
  const label = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === 'Order');
  let scrolled = 0;
  for (let e = label; e; e = e.parentElement) {
    if (e.scrollHeight > e.clientHeight + 4 && getComputedStyle(e).overflowY !== 'visible') {
      e.scrollTop = e.scrollHeight; scrolled += 1;
    }
  }
  return scrolled;
}"""


def test_the_people_disagree_line_stays_in_view(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    segment = app.queue.rows[-1].segment_id
    commit_events(
        Store.open(store),
        [LabelEvent(segment, "asphalt", "ann"), LabelEvent(segment, "snow", "bob")],
    )
    wait_for(lambda: segment in app.queue.conflicts, what="the poll read the disagreement")
    view.open_segment(segment)
    alerts = page.locator("text=/people disagree: .*ann asphalt/")
    alerts.first.wait_for(timeout=20_000)
    assert page.evaluate(CONTROLS_TO_BOTTOM) > 0  # the controls scrolled to their end

    def in_view() -> bool:
        boxes = [a.bounding_box() for a in alerts.all()]
        return any(b and b["y"] >= 0 and b["y"] + b["height"] <= 1000 for b in boxes)

    wait_for(in_view, what="the disagreement in view")
