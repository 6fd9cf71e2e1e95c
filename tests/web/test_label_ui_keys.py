"""Keys that never run ahead of the eyes, in a real chromium against a real `terrainlog label`.

One server and one store serve the whole module (browser tests are slow on shared cores);
each test opens its own page with its own author and checks that author's events.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from harness import LabelServer, input_in_row, open_ui, press, wait_ready, wait_saved
from ui_support import BROWSER_TEST, events_by, shown_segment

from terrainlog.label_ui.page import SYNC_LABEL
from terrainlog.labels.current import resolve
from terrainlog.labels.events import read_events
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium, store, server
pytestmark = BROWSER_TEST
SEGMENTS = "patch"  # the conftest `server` serves these


def sync_text(page: Any) -> str:
    return str(page.locator("#tl-sync").inner_text())


BURST = """() => {
  for (let i = 0; i < 9; i++)
    document.documentElement.dispatchEvent(new KeyboardEvent('keydown', {key: '1', bubbles: true}));
}"""


def test_keys_pressed_while_the_next_segment_draws_do_nothing(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    page = open_ui(chromium, server.url, author="kim")
    first = shown_segment(page)
    press(page, "1")  # asphalt, then the next segment
    page.evaluate(BURST)  # nine more while the label is saved and the next plots drawn
    wait_saved(page, "asphalt")
    wait_ready(page)
    time.sleep(1.0)  # any key that slipped through would have landed by now
    events = events_by(store, "kim")
    assert [(e["segment_id"], e["label"]) for e in events] == [(first, "asphalt")]
    assert shown_segment(page) != first
    ignored = page.evaluate("() => window.__tl.ignored")
    assert ignored == 9
    assert "9 keys ignored while drawing" in sync_text(page)  # the page says so
    page.close()


def test_a_held_key_labels_one_segment(server: LabelServer, chromium: Any, store: Path) -> None:
    page = open_ui(chromium, server.url, author="lea")
    first = shown_segment(page)
    page.keyboard.down("2")  # the first press of a held key
    wait_saved(page)
    wait_ready(page)  # the next segment is drawn while the key is still down
    for _ in range(15):
        page.keyboard.down("2")  # auto-repeat: keydown with repeat set
        time.sleep(0.03)
    page.keyboard.up("2")
    time.sleep(1.0)
    events = events_by(store, "lea")
    assert [e["segment_id"] for e in events] == [first]
    assert page.evaluate("() => window.__tl.ignored") == 0  # repeats are not even counted
    page.close()


NEXT_AT_ONCE = """() => new Promise(resolve => {
  const tl = window.__tl, moves = [];
  const sync = () => document.getElementById('tl-sync');
  function next() {
    const before = sync().dataset.segment, gen = tl.gen, t0 = performance.now();
    document.documentElement.dispatchEvent(new KeyboardEvent('keydown', {key: 'n', bubbles: true}));
    (function wait() {
      const drawn = tl.gen !== gen && tl.drawn === tl.gen && !tl.pending;
      if (drawn && sync().dataset.segment !== before) {
        moves.push(true);
        if (moves.length < 5) next(); else resolve({moves: moves, refused: sync().dataset.refused});
      } else if (performance.now() - t0 > 30000) {
        moves.push(false);
        resolve({moves: moves, refused: sync().dataset.refused});
      } else requestAnimationFrame(wait);
    })();
  }
  next();
})"""


# The page's acknowledgement leaves 60 ms late, so the key pressed in its frame surely
# reaches the server first (on a busy machine that happens by itself).
LATE_ACK = """el => {
  const send = el.dispatchEvent.bind(el);
  el.dispatchEvent = e => { setTimeout(() => send(e), 60); return true; };
}"""


def test_a_key_the_moment_the_plots_are_drawn_acts(server: LabelServer, chromium: Any) -> None:
    """The page's acknowledgement and viser's hotkey travel apart: N pressed in the frame the
    page acknowledges the plots (four times in a row) reaches the server before the
    acknowledgement, waits for it and acts; none is refused."""
    page = open_ui(chromium, server.url, author="ora")
    wait_ready(page)
    input_in_row(page, SYNC_LABEL).evaluate(LATE_ACK)
    assert page.evaluate(NEXT_AT_ONCE) == {"moves": [True] * 5, "refused": "0"}
    page.close()


def test_undo_walks_back_every_action(server: LabelServer, chromium: Any, store: Path) -> None:
    page = open_ui(chromium, server.url, author="max")
    before = dict(
        zip(
            *(
                resolve(read_events(Store.open(store)), "latest").column(c).to_pylist()
                for c in ("segment_id", "label")
            ),
            strict=True,
        )
    )
    labelled = []
    for key, terrain in (("3", "ice"), ("4", ""), ("6", "mud")):
        labelled.append(shown_segment(page))
        press(page, key)
        wait_saved(page, terrain)
    for _ in labelled:
        press(page, "u")
        wait_saved(page, "undo")
    wait_ready(page)
    latest = resolve(read_events(Store.open(store)), "latest")
    now = dict(
        zip(
            latest.column("segment_id").to_pylist(), latest.column("label").to_pylist(), strict=True
        )
    )
    assert [now.get(s) for s in labelled] == [before.get(s) for s in labelled]
    assert len(events_by(store, "max")) == 6  # three labels and three undo events
    assert shown_segment(page) == labelled[0]  # the last undo shows the first segment
    page.close()


KEEP_CHARTS = """() => {
  window.__tlCharts = Object.fromEntries(
    Object.entries(window.__viserTestpoints.uplots).map(([k, v]) => [k, v.chart]));
  return Object.fromEntries(Object.entries(window.__tlCharts).map(([k, c]) => [k, c.data[0][0]]));
}"""
SAME_CHARTS = """() => Object.fromEntries(Object.entries(window.__tlCharts).map(([k, c]) => {
  const now = window.__viserTestpoints.uplots[k];
  return [k, [now !== undefined && now.chart === c, c.data[0][0]]];
}))"""


@pytest.mark.slow
def test_plots_are_updated_in_place(server: LabelServer, chromium: Any) -> None:
    page = open_ui(chromium, server.url, author="ned")
    first_x = page.evaluate(KEEP_CHARTS)
    plots = page.evaluate("() => document.getElementById('tl-sync').dataset.plots.split(',')")
    assert plots and all(uuid in first_x for uuid in plots)
    for _ in range(3):
        press(page, "n")
    wait_ready(page)
    now = page.evaluate(SAME_CHARTS)
    for uuid in plots:  # every segment plot is the chart it was, holding new data
        kept, x0 = now[uuid]
        assert kept, f"plot {uuid} was rebuilt"
        assert x0 > first_x[uuid]
    page.close()
