"""Spans in a real chromium at 1600x1000 against an in-process `LabelApp` on a 40 s log cut
into 2 s windows: a drag across the whole-log strip selects a span, the page draws it, a
terrain key labels every window inside it as one action (checked in the store: the label
events and the span row), U undoes it as one; Shift+drag across a plot selects a span
without zooming, Escape clears it and the next key labels the segment alone.

One app and one page serve the module; each test leaves the page ready for the next.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import press, status_text, wait_ready, wait_saved
from review_support import window_store
from ui_support import (
    BROWSER_TEST,
    events_by,
    one_page,
    only_view,
    serving,
    shown_segment,
    wait_for,
)

from terrainlog.label_ui.app import ClientView, LabelApp
from terrainlog.labels.current import resolve
from terrainlog.labels.events import read_events
from terrainlog.labels.spans import active_spans, read_spans
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST
WAIT_S = 60.0  # generous: a loaded machine draws slowly


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return window_store(tmp_path_factory, "ui-spans")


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
    return only_view(app, page, timeout_s=WAIT_S)


def windows_at(store: Path, starts: set[int]) -> set[str]:
    """The window segments of the store starting at sample indices `starts`."""
    table = Store.open(store).segments_table()
    rows = table.filter(pc.equal(table.column("kind"), "window")).to_pylist()
    return {r["segment_id"] for r in rows if r["start_index"] in starts}


def labels_now(store: Path, segments: set[str]) -> dict[str, str]:
    """segment -> current label (the `latest` rule) of those of `segments` labelled."""
    current = resolve(read_events(Store.open(store)), "latest").to_pylist()
    return {r["segment_id"]: r["label"] for r in current if r["segment_id"] in segments}


# x (page px) of times on the chart `which` ('strip' or the first plot), its y middle, and
# whether the chart holds data; the span band's left and width in the chart (or null).
CHART_AT = """([which, times]) => {
  const s = document.getElementById('tl-sync');
  const reg = window.__viserTestpoints.uplots;
  const id = which === 'strip' ? s.dataset.strip : s.dataset.plots.split(',')[0];
  const c = reg[id].chart, r = c.over.getBoundingClientRect();
  const band = c.over.querySelector('.tl-span-sel');
  const shown = band && band.style.display !== 'none';
  return {
    xs: times.map(t => r.left + c.valToPos(t, 'x')), y: r.top + r.height / 2,
    points: c.data[0].length, range: [c.scales.x.min, c.scales.x.max],
    valid: r.top >= 0 && r.bottom <= innerHeight,
    band: shown ? [parseFloat(band.style.left), parseFloat(band.style.width)] : null,
    px: times.map(t => c.valToPos(t, 'x')),
  };
}"""


def drag(page: Any, xs: list[float], y: float, shift: bool = False) -> None:
    if shift:
        page.keyboard.down("Shift")
    page.mouse.move(xs[0], y)
    page.mouse.down()
    page.mouse.move((xs[0] + xs[1]) / 2, y, steps=4)
    page.mouse.move(xs[1], y, steps=4)
    page.mouse.up()
    if shift:
        page.keyboard.up("Shift")


def test_a_strip_drag_labels_the_windows_inside_and_undo_reverts_them(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    duration = 40.0
    at = wait_for(
        lambda: (
            (c := page.evaluate(CHART_AT, ["strip", [9.5, 16.5]]))["points"] > 2
            and c["range"][1] >= duration - 0.1
            and c
        ),
        timeout_s=WAIT_S,
        what="the whole-log strip drawn",
    )
    shown = shown_segment(page)
    history = len(view.history)
    drag(page, at["xs"], at["y"])
    selection = wait_for(
        lambda: view.spans_panel.selection, timeout_s=WAIT_S, what="the span selected"
    )
    assert abs(selection[1] - 9.5) < 0.2 and abs(selection[2] - 16.5) < 0.2, selection
    assert shown_segment(page) == shown  # a drag is no click: the segment stays
    page.get_by_text("3 window segments inside it").wait_for(timeout=60_000)
    band = wait_for(
        lambda: page.evaluate(CHART_AT, ["strip", list(selection[1:])])["band"],
        timeout_s=WAIT_S,
        what="the span drawn on the strip",
    )
    px = page.evaluate(CHART_AT, ["strip", list(selection[1:])])["px"]
    assert abs(band[0] - px[0]) < 3 and abs(band[0] + band[1] - px[1]) < 3, (band, px)

    terrain = app.terrains[2]
    wait_ready(page, timeout_s=WAIT_S)
    press(page, "3")
    text = wait_saved(page, "got the label", timeout_s=WAIT_S)
    assert f"→ {terrain}: 3 window segments" in text, text
    inside = windows_at(store, {1000, 1200, 1400})
    assert len(inside) == 3
    spanned = [e for e in events_by(store, "lee") if str(e["note"] or "").startswith("span ")]
    assert {e["segment_id"] for e in spanned} == inside
    assert {e["label"] for e in spanned} == {terrain}
    assert all(e["confidence"] == 1.0 for e in spanned)  # wholly inside: purity 1
    assert labels_now(store, inside) == dict.fromkeys(inside, terrain)
    (span,) = active_spans(Store.open(store))
    assert (span.label, span.kind, span.author) == (terrain, "window", "lee")
    assert abs(span.start_index - 950) <= 20 and abs(span.end_index - 1650) <= 20
    assert len(view.history) == history + 1  # one action for the three
    wait_for(
        lambda: view.spans_panel.selection is None, timeout_s=WAIT_S, what="the selection cleared"
    )
    wait_for(
        lambda: page.evaluate(CHART_AT, ["strip", [9.5, 16.5]])["band"] is None,
        timeout_s=WAIT_S,
        what="the band gone",
    )

    wait_ready(page, timeout_s=WAIT_S)
    press(page, "u")
    wait_saved(page, "undo of the span: 3 segments", timeout_s=WAIT_S)
    assert labels_now(store, inside) == {}  # unlabelled again, as before the span
    assert active_spans(Store.open(store)) == []
    undo = [s for s in read_spans(Store.open(store)) if s.undoes == span.span_id]
    assert len(undo) == 1 and len(undo[0].event_ids) == 3
    assert len(view.history) == history


def test_shift_drag_on_a_plot_selects_escape_clears_and_a_key_labels_one(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    wait_ready(page, timeout_s=WAIT_S)
    shown = shown_segment(page)
    plot = page.evaluate(CHART_AT, ["plot", [0.0, 0.0]])
    low, high = plot["range"]
    a, b = low + 0.3 * (high - low), low + 0.7 * (high - low)
    at = page.evaluate(CHART_AT, ["plot", [a, b]])
    assert at["valid"], at  # the plot is in view
    drag(page, at["xs"], at["y"], shift=True)
    selection = wait_for(
        lambda: view.spans_panel.selection, timeout_s=WAIT_S, what="the span selected"
    )
    offset = view.signals_panel.offset
    assert abs(selection[1] - (a - offset)) < 0.05 and abs(selection[2] - (b - offset)) < 0.05
    wait_for(
        lambda: page.evaluate(CHART_AT, ["plot", list(selection[1:])])["band"],
        timeout_s=WAIT_S,
        what="the span drawn on the plot",
    )
    after = page.evaluate(CHART_AT, ["plot", [a, b]])
    assert after["range"] == [low, high]  # Shift+drag selects, it does not zoom
    page.get_by_text("Esc clears the span").wait_for(timeout=60_000)

    wait_ready(page, timeout_s=WAIT_S)
    page.keyboard.press("Escape")
    wait_for(
        lambda: view.spans_panel.selection is None, timeout_s=WAIT_S, what="Escape clears the span"
    )
    wait_for(
        lambda: page.evaluate(CHART_AT, ["plot", [a, b]])["band"] is None,
        timeout_s=WAIT_S,
        what="the band gone from the plot",
    )
    page.get_by_text("No span selected").wait_for(timeout=60_000)
    before = len(events_by(store, "lee"))
    wait_ready(page, timeout_s=WAIT_S)
    press(page, "1")
    wait_saved(page, "label: 1 segment", timeout_s=WAIT_S)
    events = events_by(store, "lee")
    assert len(events) == before + 1  # the segment alone
    assert events[-1]["segment_id"] == shown and not str(events[-1]["note"] or "")
    assert "Saved" in status_text(page)
