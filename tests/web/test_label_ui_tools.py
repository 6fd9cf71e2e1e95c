"""The labeller's tools beyond keys, in a real chromium against an in-process `LabelApp` on a
simulated hexapod's contacts that a model has suggested labels for: the suggestion as colour
on the plots and the path, a shared crosshair, the clickable whole-log strip, the queue
search, and typing a terrain the taxonomy lacks.

One app and one page serve the module (browser tests are slow on shared cores); each test
leaves the page ready for the next.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import (
    LabelServer,
    blur,
    free_port,
    input_in_row,
    open_ui,
    status_text,
    wait_ready,
    wait_saved,
)
from ui_support import (
    BROWSER_TEST,
    events_by,
    segment_info,
    shown_segment,
    simulated_store,
    wait_for,
)

from terrainlog.label_ui.app import (
    SUGGESTED_SCALE,
    UNLABELLED,
    ClientView,
    LabelApp,
    suggestion_colour,
    wait_for_clients,
)
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.views import LogViews
from terrainlog.labels.events import LabelEvent, commit_events
from terrainlog.labels.taxonomy import store_taxonomy
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium, store, server
pytestmark = BROWSER_TEST
SUGGESTED = ("ice", "mud", "gravel")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Contacts of a simulated hexapod; a model suggested a terrain for every one of them."""
    root = simulated_store(tmp_path_factory, "ui-tools")
    opened = Store.open(root)
    segments = opened.segments_table()
    contacts = segments.filter(pc.equal(segments.column("kind"), "contact"))
    events = [
        LabelEvent(
            segment_id,
            SUGGESTED[i % 3],
            "model:r1",
            origin="model:r1",
            confidence=round(0.15 + 0.8 * ((i * 7) % 10) / 10, 2),
        )
        for i, segment_id in enumerate(contacts.column("segment_id").to_pylist())
    ]
    commit_events(opened, events)
    return root


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    opened = Store.open(store)
    running = LabelApp(
        LabelSession(opened, SegmentQueue.open(opened, kind="contact")),
        LogViews(opened),
        port=free_port(),
    )
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture(scope="module")
def page(app: LabelApp, chromium: Any) -> Iterator[Any]:
    opened = open_ui(chromium, app.url, author="uma")
    wait_for_clients(app, 1)
    yield opened
    opened.close()


@pytest.fixture
def view(app: LabelApp, page: Any) -> ClientView:
    wait_ready(page)
    (only,) = app.clients()
    return only


MODEL_BANDS = """() => {
  const s = document.getElementById('tl-sync');
  return s.dataset.plots.split(',').map(id => {
    const c = window.__viserTestpoints.uplots[id].chart;
    const i = c.series.findIndex(x => x.label === 'model');
    return [c.series[i].fill(c, i), Math.max(...c.data[i])];
  });
}"""


def test_a_models_suggestion_colours_the_plots_and_the_path(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    segment = shown_segment(page)
    label, confidence = app.queue.suggestions[segment]
    red, green, blue = app.colours[label]
    colour = f"rgba({red},{green},{blue},0.3)"
    bands = wait_for(
        lambda: (b := page.evaluate(MODEL_BANDS)) and all(f == colour for f, _h in b) and b,
        what="every plot's model band in the suggested terrain's colour",
    )
    assert len(bands) >= 2
    assert all(abs(height - confidence) < 1e-9 for _f, height in bands)  # as high as sure
    assert f"model suggests {label} ({confidence:.2f})" in page.inner_text("body")
    wait_for(lambda: segment in view._marker_looks, what="the path's markers, after the plots")
    others = [s for s in view._marker_looks if s != segment and s not in app.queue.labels]
    assert others
    for other in others:  # unlabelled markers: the suggestion, pale and small
        hint, sure = app.queue.suggestions[other]
        assert view._marker_looks[other] == (
            suggestion_colour(app.colours[hint], sure),
            SUGGESTED_SCALE,
        )
        assert view._marker_looks[other][0] != UNLABELLED
    assert view._marker_looks[segment][1] == 2.5  # the shown one: large


CURSORS = """() => document.getElementById('tl-sync').dataset.plots.split(',').map(id => {
  const c = window.__viserTestpoints.uplots[id].chart;
  return [c.cursor.idx, c.cursor.left, c.data[0][c.cursor.idx ?? 0]];
})"""
PLOT_BOX = """([n, share]) => {
  const id = document.getElementById('tl-sync').dataset.plots.split(',')[n];
  const over = window.__viserTestpoints.uplots[id].chart.over;
  over.scrollIntoView({block: 'center'});
  const r = over.getBoundingClientRect();
  return [r.left + share * r.width, r.top + r.height / 2];
}"""


def test_the_plots_share_one_crosshair(page: Any, view: ClientView) -> None:
    for share in (0.3, 0.7):
        x, y = page.evaluate(PLOT_BOX, [0, share])
        page.mouse.move(x, y, steps=3)
        cursors = wait_for(
            lambda: (c := page.evaluate(CURSORS)) and c[-1][0] is not None and c,
            what="the crosshair on the last plot",
        )
        times = {round(t, 6) for _i, _left, t in cursors}
        assert len(times) == 1, cursors  # every plot's crosshair at the same time
        assert max(left for _i, left, _t in cursors) - min(left for _i, left, _t in cursors) < 2
    page.mouse.move(5, 5)


STRIP_AT = """(t) => {
  const s = document.getElementById('tl-sync');
  const c = window.__viserTestpoints.uplots[s.dataset.strip].chart;
  c.over.scrollIntoView({block: 'center'});
  const r = c.over.getBoundingClientRect();
  const [lo, hi] = s.dataset.mark.split('|').map(Number);
  const drawn = window.__tl.markDrawn === s.dataset.mark ? window.__tl.markPx : null;
  return [r.left + c.valToPos(t, 'x'), r.top + r.height / 2, lo, hi, drawn, c.data[0].length];
}"""


STRIP_RANGE = """() => {
  const s = document.getElementById('tl-sync');
  const c = window.__viserTestpoints.uplots[s.dataset.strip].chart;
  return [c.scales.x.min, c.scales.x.max];
}"""


def test_clicking_the_whole_log_strip_opens_the_segment_there(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    shown = app.queue.row(shown_segment(page))
    rate = app.views.log(shown.log_id).rate_hz
    same = [
        r
        for r in app.queue.of_log(shown.log_id)
        if (r.member, r.detector) == (shown.member, shown.detector)
    ]
    target = max(same, key=lambda r: abs(r.start_index - shown.start_index))
    middle = (target.start_index + target.end_index) / 2 / rate
    x, y, lo, hi, drawn, _points = wait_for(
        lambda: (at := page.evaluate(STRIP_AT, middle))[4] is not None and at[5] > 2 and at,
        what="the strip and its mark drawn",
    )
    assert lo <= shown.start_index / rate and hi >= shown.end_index / rate  # marks the shown
    assert drawn >= 2
    span = page.evaluate(STRIP_RANGE)
    assert span[0] <= 0.01 and span[1] >= app.views.log(shown.log_id).sample_count / rate - 0.1
    page.mouse.click(x, y)
    wait_for(lambda: shown_segment(page) == target.segment_id, what="the clicked segment open")
    assert view.current == target.segment_id
    wait_for(
        lambda: (at := page.evaluate(STRIP_AT, middle))[4] is not None and at[2] <= middle <= at[3],
        what="the mark on the opened segment",
    )


def search(page: Any, text: str) -> None:
    field = input_in_row(page, "Search queue")
    field.fill(text)
    blur(page)


def test_the_queue_search_lists_matches_and_opens_a_hit(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    target = next(s for s in view.order_ids[5:] if s != view.current)
    search(page, target[:5])
    hit = page.locator(f"[data-tl-segment='{target}']")
    hit.wait_for(timeout=10_000)
    listed = page.locator("[data-tl-segment]").evaluate_all(
        "els => els.map(e => e.getAttribute('data-tl-segment'))"
    )
    assert target in listed and all(s.startswith(target[:5]) for s in listed)
    hit.click()
    wait_for(lambda: shown_segment(page) == target, what="the search hit open")
    search(page, "mud")  # by label: the model's suggestion here
    wait_for(lambda: "matches (click to open)" in page.inner_text("body"), what="mud hits")
    listed = page.locator("[data-tl-segment]").evaluate_all(
        "els => els.map(e => e.getAttribute('data-tl-segment'))"
    )
    assert listed and all(app.queue.suggestions[s][0] == "mud" for s in listed)
    search(page, "")


def type_terrain(page: Any, name: str) -> None:
    input_in_row(page, "New terrain").fill(name)
    blur(page)
    page.get_by_role("button", name="Add terrain and label").click()


def test_typing_a_new_terrain_saves_it_and_a_bad_name_is_refused(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    type_terrain(page, "Lava Rock")
    wait_for(lambda: "Not saved" in status_text(page), what="the refusal")
    refusal = status_text(page)
    assert "taxonomy.yaml" in refusal and "lava_rock" in refusal  # the file and the fix
    assert "lava_rock" not in store_taxonomy(Store.open(store)).terrains
    wait_ready(page)
    segment = shown_segment(page)
    type_terrain(page, "lava")
    wait_for(lambda: status_text(page) != refusal, what="the new terrain's action")
    saved = wait_saved(page, "lava")
    assert "added to the taxonomy" in saved
    assert "lava" in store_taxonomy(Store.open(store)).terrains
    mine = [(e["segment_id"], e["label"]) for e in events_by(store, "uma")]
    assert mine == [(segment, "lava")]  # never a silent asphalt
    input_in_row(page, "Other terrain").click()  # the dropdown lists it now
    page.get_by_role("option", name="lava", exact=True).wait_for(timeout=5000)
    blur(page)
    page.keyboard.press("Escape")


@pytest.mark.slow
def test_a_patch_the_robot_stood_still_through_is_not_shown_first(
    chromium: Any, tmp_path: Path
) -> None:
    from conftest import ingest_cli

    mixed = Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc" / "MIXED"
    root = tmp_path / "store"
    assert ingest_cli(str(mixed), "--profile", "husky-borealtc", "--store", str(root)) == 0
    queue = SegmentQueue.open(Store.open(root), kind="patch")
    standing = min(queue.rows, key=lambda r: r.start_index)  # the run's first patch
    assert (standing.end_ns - standing.start_ns) / 1e9 > 40  # 0.3 m over 43 s at the start
    with LabelServer(root, "--segments", "patch") as server:
        page = open_ui(chromium, server.url, author="vic")
        first = queue.row(shown_segment(page))
        assert (first.end_ns - first.start_ns) / 1e9 < 5  # a moving patch first
        search(page, standing.segment_id[:8])
        page.locator(f"[data-tl-segment='{standing.segment_id}']").click()
        wait_for(lambda: shown_segment(page) == standing.segment_id, what="the standing patch")
        place = int(segment_info(page).split(" of ")[0].rsplit("·", 1)[1])
        moving = [
            r
            for r in queue.rows
            if r.segment_id not in queue.labels and r.segment_id not in queue.standing
        ]
        assert place > len(moving)  # after every unlabelled patch the robot moved through
        page.close()
