"""Signals and focus in a real chromium at 1600x1000 against an in-process `LabelApp`, on a
20 s CSV log of four channels in 2 s windows: a sine, an all-zero current, a constant
distance and a force that has no samples in the log's first half (NaN there, dropped at
ingest). A flat row gets a small y range around its value (not uPlot's 0 to 100), a row
without data says "no data" on an axis without values, and once the force has samples its
row is an ordinary one again. After a button or after Enter in a text field the keyboard
focus is back on the page, so the next key labels.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ingest_cli
from harness import input_in_row, wait_ready, wait_saved
from ui_support import BROWSER_TEST, events_by, one_page, only_view, serving, wait_for

from terrainlog.label_ui.app import ClientView, LabelApp
from terrainlog.label_ui.signals import FLAT_PAD, y_range

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST
WAIT_S = 60.0  # generous: a loaded machine draws slowly
GRAVITY = 9.81  # the constant distance channel's value

PROFILE = """\
name: ui-flat-signals
robot: test
description: a sine, a zero, a constant and a half-missing signal (label UI signal tests)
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
  wheels:
    from: {file: run}
    fields:
      left.current: {column: zero, unit: A}
  travel:
    from: {file: run}
    fields:
      distance: {column: still, unit: m}
  wrench:
    from: {file: run}
    fields:
      lf.force.z: {column: force, unit: N}
segments:
  - kind: window
    length_s: 2.0
    stride_s: 2.0
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ui-signals")
    runs = out / "runs"
    runs.mkdir()
    t = np.arange(2000) / 100.0
    force = np.where(t < 10.0, np.nan, 20.0 + 5.0 * np.cos(t))
    columns = [t, np.sin(t), np.zeros_like(t), np.full_like(t, GRAVITY), force]
    np.savetxt(
        runs / "run_01.csv",
        np.column_stack(columns),
        fmt="%.5f",
        delimiter=",",
        header="time,ax,zero,still,force",
        comments="",
    )
    (out / "profile.yaml").write_text(PROFILE)
    root = out / "store"
    assert ingest_cli(str(runs), "--profile", str(out / "profile.yaml"), "--store", str(root)) == 0
    return root


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    with serving(store, kind="window") as running:
        yield running


@pytest.fixture(scope="module")
def page(app: LabelApp, chromium: Any) -> Iterator[Any]:
    with one_page(app, chromium, author="fay") as opened:
        yield opened


@pytest.fixture
def view(app: LabelApp, page: Any) -> ClientView:
    return only_view(app, page, timeout_s=WAIT_S)


# Every plot row of `segment` once the page has drawn it, by title: its y scale, the y
# axis' tick labels and whether the page wrote "no data" across it (null until drawn).
ROWS = """(segment) => {
  const s = document.getElementById('tl-sync');
  if (!s || s.dataset.segment !== segment) return null;
  const reg = (window.__viserTestpoints || {}).uplots || {};
  const ids = s ? s.dataset.plots.split(',').filter(Boolean) : [];
  if (!ids.length || ids.some(id => !reg[id] || !reg[id].chart)) return null;
  if (window.__tl.drawn !== window.__tl.gen) return null;
  const out = {};
  for (const id of ids) {
    const u = reg[id].chart, title = u.root.querySelector('.u-title');
    out[title ? title.textContent : id] = {
      min: u.scales.y.min, max: u.scales.y.max, noData: u.__tlNoData,
      ticks: (u.axes[1]._values || []).filter(v => v !== null && v !== '').length,
      stroke: String(u.axes[1].stroke ? u.axes[1].stroke(u, 1) : ''),
    };
  }
  return out;
}"""


def windows(app: LabelApp) -> list[str]:
    return [r.segment_id for r in sorted(app.queue.rows, key=lambda r: r.start_index)]


def every_channel(view: ClientView) -> None:
    with view.lock:  # as a labeller ticking every channel
        for channel, box in view.signals_panel.channel_boxes.items():
            box.value = True
            view.signals_panel.shown_channels[channel] = True


def shown_rows(page: Any, view: ClientView, segment: str, count: int) -> dict[str, Any]:
    def ready() -> dict[str, Any] | None:
        rows = page.evaluate(ROWS, segment)  # drawn by the page for `segment`
        drawn = rows and all(r["noData"] is not None for r in rows.values())
        return rows if drawn and len(rows) == count else None

    found: dict[str, Any] = wait_for(ready, timeout_s=WAIT_S, what=f"{count} rows of {segment}")
    return found


def test_y_range_of_flat_empty_and_ordinary_data() -> None:
    assert y_range(np.zeros((1, 50))).look == "flat"
    assert (y_range(np.zeros(5)).low, y_range(np.zeros(5)).high) == (-1.0, 1.0)
    flat = y_range(np.array([[3.0, 3.0, np.nan], [3.0, 3.0, 3.0]]))
    assert (flat.look, flat.low, flat.high) == ("flat", 3.0 - 0.3, 3.0 + 0.3)
    negative = y_range(np.full(4, -50.0))
    assert negative.low < -50.0 < negative.high
    assert y_range(np.array([np.nan, np.inf, -np.inf])).look == "empty"
    assert y_range(np.array([0.0, 1e-3])).look == "auto"


def test_a_flat_row_gets_a_small_range_and_a_row_without_data_says_so(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    every_channel(view)
    ids = windows(app)
    view.open_segment(ids[1])  # 2 to 4 s: the force has no samples yet
    rows = shown_rows(page, view, ids[1], 4)
    titles = sorted(rows)
    current = next(t for t in titles if t.startswith("wheels"))
    distance = next(t for t in titles if t.startswith("travel"))
    force = next(t for t in titles if t.startswith("wrench"))
    sine = next(t for t in titles if t.startswith("imu"))
    assert (rows[current]["min"], rows[current]["max"]) == (-1.0, 1.0), rows  # not 0..100
    pad = FLAT_PAD * GRAVITY
    assert rows[distance]["min"] == pytest.approx(GRAVITY - pad), rows
    assert rows[distance]["max"] == pytest.approx(GRAVITY + pad), rows
    assert force.endswith("· no data"), rows
    assert rows[force]["noData"] and not rows[current]["noData"], rows
    assert rows[force]["stroke"] == "rgba(0,0,0,0)", rows  # no values to misread
    assert rows[sine]["min"] < -0.5 and 0.5 < rows[sine]["max"] < 2.0, rows  # its own range
    for title in (current, distance, sine):
        assert rows[title]["ticks"] > 0 and rows[title]["stroke"] != "rgba(0,0,0,0)", rows

    view.open_segment(ids[7])  # 14 to 16 s: the force has samples
    later = shown_rows(page, view, ids[7], 4)
    force_now = next(t for t in later if t.startswith("wrench"))
    assert force_now == force.removesuffix(" · no data"), later
    assert not later[force_now]["noData"], later
    low, high = later[force_now]["min"], later[force_now]["max"]
    # 20 + 5 cos(t) over 13.8..16.2 s (the window and its context): 15.0 to 21.8 N
    assert 10.0 < low <= 15.01 and 21.8 <= high < 30.0, later  # the data's own range
    assert later[force_now]["stroke"] != "rgba(0,0,0,0)", later


FOCUSED = "() => document.activeElement ? document.activeElement.tagName : ''"


def test_after_a_button_or_enter_in_a_text_field_the_next_key_labels(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    wait_ready(page, timeout_s=WAIT_S)
    page.get_by_role("button", name="Next [N]").click()  # a button, by the mouse
    wait_for(lambda: page.evaluate(FOCUSED) != "BUTTON", timeout_s=WAIT_S, what="focus back")
    wait_ready(page, timeout_s=WAIT_S)
    first = view.current
    page.keyboard.press("2")
    wait_saved(page, "flooring", timeout_s=WAIT_S)
    assert [e["segment_id"] for e in events_by(store, "fay")][-1:] == [first]

    note = input_in_row(page, "Note")
    note.click()
    note.fill("stones")
    wait_for(lambda: view.labelling_panel.note.value == "stones", what="the note on the server")
    page.keyboard.press("3")  # typed into the field: no label
    wait_for(lambda: note.input_value() == "stones3", what="the key typed into the note")
    note.press("Backspace")
    wait_for(lambda: view.labelling_panel.note.value == "stones", what="the note again")
    note.press("Enter")  # done typing: the page takes the keys back
    wait_for(lambda: page.evaluate(FOCUSED) != "INPUT", timeout_s=WAIT_S, what="focus back")
    wait_ready(page, timeout_s=WAIT_S)
    second = view.current
    page.keyboard.press("3")
    wait_saved(page, "ice", timeout_s=WAIT_S)
    last = events_by(store, "fay")[-1]
    assert (last["segment_id"], last["label"], last["note"]) == (second, "ice", "stones")
    assert [e["label"] for e in events_by(store, "fay")] == ["flooring", "ice"]
    note.fill("")
    wait_for(lambda: view.labelling_panel.note.value == "", what="the note cleared")
