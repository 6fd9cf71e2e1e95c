"""Contact review in a real chromium: one-key accept, refused actions that stay, rejected
contacts that count as reviewed, the detector filter, boundaries by keys and by dragging
across a plot (values shown, shading following), recorded as the corrected segment."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

from harness import (
    LabelServer,
    blur,
    choose,
    generation,
    input_in_row,
    open_ui,
    press,
    screenshot,
    status_text,
    wait_ready,
    wait_saved,
)
from ui_support import BROWSER_TEST, events_by, segment_info, shown_segment, wait_for

from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium, store, server
pytestmark = BROWSER_TEST
SEGMENTS = "contact"  # the conftest `server` serves these


def bounds_text(page: Any) -> str:
    return str(page.locator("text=/^start .* s · end .* s/").first.inner_text())


def test_accept_is_one_key_and_a_refused_accept_stays(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    page = open_ui(chromium, server.url, author="fay")
    before = generation(page)
    choose(page, "Detector", "wrench/force.z")  # one detector, each segment says which
    wait_ready(page, after=before)
    assert "detector wrench/force.z" in segment_info(page)
    first = shown_segment(page)
    press(page, "a")  # nothing to accept yet: no label, no model, no previous label
    wait_for(lambda: "Not saved" in status_text(page), what="the refusal")
    wait_ready(page)
    time.sleep(0.5)
    assert shown_segment(page) == first  # refused: the page stays on the segment
    press(page, "1")  # asphalt, and on to the next contact
    wait_saved(page, "asphalt")
    wait_ready(page)
    second = shown_segment(page)
    assert second != first
    assert "Accept [A] confirms asphalt (your previous label)" in page.inner_text("body")
    press(page, "a")  # one key: the proposal is accepted, and on to the next
    wait_saved(page, "accept")
    wait_ready(page)
    third = shown_segment(page)
    assert third not in (first, second)
    press(page, "r")  # reject: the label is cleared, the contact counts as reviewed
    wait_saved(page, "reject")
    wait_for(lambda: "reviewed by people: 3 of" in page.inner_text("body"), what="progress")
    events = events_by(store, "fay")
    assert [(e["segment_id"], e["label"], e["note"]) for e in events] == [
        (first, "asphalt", None),
        (second, "asphalt", "contact accepted"),
        (third, None, "contact rejected"),
    ]
    page.close()


PLOT_BAND = """() => {
  const id = document.getElementById('tl-sync').dataset.plots.split(',')[0];
  const c = window.__viserTestpoints.uplots[id].chart;
  const b = c.__tlBands, px = window.devicePixelRatio || 1, box = c.bbox;
  function shade(t, dx) {  // the commonest opacity a few pixels beside time t, down the plot
    const x = Math.round(c.valToPos(t, 'x', true) + dx * px), seen = {};
    for (let k = 1; k < 12; k++) {
      const y = Math.round(box.top + k * box.height / 12);
      const r = c.ctx.getImageData(x, y, 1, 1).data[3];
      seen[r] = (seen[r] || 0) + 1;
    }
    return Number(Object.entries(seen).sort((p, q) => q[1] - p[1])[0][0]);
  }
  return [b.lo, b.hi, [shade(b.lo, -4), shade(b.lo, 4), shade(b.hi, -4), shade(b.hi, 4)]];
}"""
PLOT_BOX = """() => {
  const id = document.getElementById('tl-sync').dataset.plots.split(',')[0];
  const c = window.__viserTestpoints.uplots[id].chart;
  const r = c.over.getBoundingClientRect();
  const xs = c.data[0];
  const first = c.valToPos(xs[0], 'x'), last = c.valToPos(xs[xs.length - 1], 'x');
  return [r.left, r.top, r.height, first, last];
}"""


def shaded_from_to(band: list[Any]) -> bool:
    """True when the plot's canvas (transparent where nothing is drawn) is shaded just inside
    the band's edges and not outside them (or the band starts at the plot's start)."""
    before, after_start, before_end, after = band[2]
    shaded = 0.12 * 255  # the shading's opacity
    return bool(
        abs(after_start - shaded) <= 4
        and abs(before_end - shaded) <= 4
        and after == 0
        and (before == 0 or band[0] < 0.03)
    )


def numbers(text: str) -> tuple[float, float]:
    found = re.search(r"start ([0-9.]+) s · end ([0-9.]+) s", text)
    assert found, text
    return float(found.group(1)), float(found.group(2))


def test_boundaries_by_keys_and_by_dragging_record_the_corrected_segment(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    page = open_ui(chromium, server.url, author="gus")
    input_in_row(page, "Label and next").uncheck()
    blur(page)
    old = shown_segment(page)
    start, end = numbers(bounds_text(page))
    press(page, "x")  # the start 10 ms later, twice
    press(page, "x")
    wait_for(lambda: "start +20 ms" in bounds_text(page), what="the nudge shown")
    band = wait_for(
        lambda: (b := page.evaluate(PLOT_BAND)) and b[0] >= start + 0.019 and b,
        what="the shading follows the start",
    )
    assert shaded_from_to(band), band  # drawn where it says
    left, top, height, x_first, x_last = page.evaluate(PLOT_BOX)
    y = top + height / 2
    a, b = left + x_first + 0.3 * (x_last - x_first), left + x_first + 0.7 * (x_last - x_first)
    page.mouse.move(a, y)
    page.mouse.down()
    page.mouse.move(b, y, steps=8)
    page.mouse.up()
    wait_for(lambda: numbers(bounds_text(page)) != (start + 0.02, end), what="drag applied")
    low, high = numbers(bounds_text(page))
    assert low > start + 0.02 and high < end + 1.0 and high > low
    band = wait_for(
        lambda: (b := page.evaluate(PLOT_BAND)) and abs(b[0] - low) < 0.02 and b,
        what="the shading follows the drag",
    )
    assert abs(band[0] - low) < 0.02 and abs(band[1] - high) < 0.02
    assert shaded_from_to(band), band
    screenshot(page, "label-ui-contact-drag")
    press(page, "s")  # save the boundaries: a corrected segment
    wait_saved(page, "correct")
    wait_ready(page)
    new = shown_segment(page)
    assert new != old
    rows = {r["segment_id"]: r for r in Store.open(store).segments_table().to_pylist()}
    rate = Store.open(store).logs_table().to_pylist()[0]["rate_hz"]
    assert abs(rows[new]["start_index"] / rate - low) < 0.006
    assert abs(rows[new]["end_index"] / rate - high) < 0.006
    assert rows[new]["params"] == rows[old]["params"]
    events = events_by(store, "gus")
    assert [(e["segment_id"], e["label"]) for e in events] == [(old, None)]
    assert events[0]["note"] == f"replaced by {new}"
    page.close()


ROWS_IN_VIEW = """() => {
  const s = document.getElementById('tl-sync');
  const reg = (window.__viserTestpoints || {}).uplots || {};
  return s.dataset.plots.split(',').map(id => {
    const r = reg[id] && reg[id].chart ? reg[id].chart.root.getBoundingClientRect() : null;
    return r !== null && r.top >= 0 && r.bottom <= innerHeight && r.height > 0;
  });
}"""


def assert_review_in_view(page: Any) -> None:
    """Accept, Reject, what Accept confirms, the boundaries and every plot row: inside the
    1600x1000 window, nothing to scroll to."""
    wanted = {
        "accept": page.get_by_role("button", name="Accept contact [A]"),
        "reject": page.get_by_role("button", name="Reject contact [R]"),
        "proposal": page.locator("text=/Accept \\[A\\] confirms|No label to accept yet/").first,
        "readout": page.locator("text=/^start .* s · end .* s/").first,
    }
    for what, locator in wanted.items():
        locator.wait_for(timeout=20_000)
        box = locator.bounding_box()
        assert box is not None and box["height"] > 0, what
        assert box["y"] >= 0 and box["y"] + box["height"] <= 1000, (what, box)
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1600, (what, box)
    rows = wait_for(lambda: (r := page.evaluate(ROWS_IN_VIEW)) and all(r) and r, what="rows")
    assert rows


def test_the_review_is_in_view_and_a_corrected_contact_keeps_its_label(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    page = open_ui(chromium, server.url, author="jon")  # 1600x1000
    assert_review_in_view(page)
    input_in_row(page, "Label and next").uncheck()
    blur(page)
    labelled = shown_segment(page)
    press(page, "2")  # flooring, and stay
    wait_saved(page, "flooring")
    press(page, "x")
    wait_for(lambda: "start +10 ms" in bounds_text(page), what="the nudge shown")
    press(page, "s")
    wait_saved(page, "correct")
    wait_for(lambda: shown_segment(page) != labelled, what="the corrected segment shown")
    corrected = shown_segment(page)
    assert "label: flooring by jon" in segment_info(page)  # no second A
    press(page, "n")  # unlabelled: Accept would confirm jon's previous label
    wait_for(lambda: shown_segment(page) != corrected, what="the next contact")
    proposed = shown_segment(page)
    wait_for(lambda: "confirms flooring" in page.inner_text("body"), what="the proposal")
    press(page, "c")
    wait_for(lambda: "end -10 ms" in bounds_text(page), what="the nudge shown")
    press(page, "s")
    wait_saved(page, "correct")
    wait_for(lambda: shown_segment(page) != proposed, what="the second correction shown")
    assert "label: flooring by jon" in segment_info(page)
    second = shown_segment(page)
    events = [(e["segment_id"], e["label"] or "") for e in events_by(store, "jon")]
    assert events[0] == (labelled, "flooring")  # then two corrections, a commit each
    assert sorted(events[1:3]) == sorted([(corrected, "flooring"), (labelled, "")])
    assert sorted(events[3:]) == sorted([(second, "flooring"), (proposed, "")])
    page.close()


def test_a_stance_two_detectors_found_is_shown_once(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    segments = Store.open(store).segments_table().to_pylist()
    contacts = [s for s in segments if s["kind"] == "contact"]
    by_detector: dict[str, list[dict[str, Any]]] = {}
    for s in contacts:
        params = json.loads(s["params"])
        by_detector.setdefault(f"{params['channel']}/{params['field']}", []).append(s)
    assert len(by_detector) == 2, sorted(by_detector)
    first, second = sorted(by_detector)

    def same_stance(a: dict[str, Any], b: dict[str, Any]) -> bool:
        shared = min(a["end_index"], b["end_index"]) - max(a["start_index"], b["start_index"])
        shorter = min(a["end_index"] - a["start_index"], b["end_index"] - b["start_index"])
        return a["member"] == b["member"] and a["log_id"] == b["log_id"] and shared >= shorter / 2

    twins = [b for b in by_detector[second] if any(same_stance(a, b) for a in by_detector[first])]
    assert twins  # the simulated hexapod's two detectors find many stances both
    page = open_ui(chromium, server.url, author="kay")
    count = wait_for(
        lambda: re.search(r"this view: (\d+) segments", page.inner_text("body")), what="count"
    )
    assert int(count.group(1)) == len(contacts) - len(twins)  # each stance once
    before = generation(page)
    choose(page, "Detector", second)  # asked for: that detector's contacts, every one
    wait_ready(page, after=before)
    wait_for(
        lambda: f"this view: {len(by_detector[second])} segments" in page.inner_text("body"),
        what="the detector's own count",
    )
    page.close()
