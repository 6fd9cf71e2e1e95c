"""The labeller's tools beyond keys, in a real chromium against an in-process `LabelApp` on a
simulated hexapod's contacts that a model has suggested labels for: the suggestion as colour
on the plots and the path, a shared crosshair, the clickable whole-log strip, the queue
search, and typing a terrain the taxonomy lacks.

One app and one page serve the module (browser tests are slow on shared cores); each test
leaves the page ready for the next.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pytest
from harness import (
    LabelServer,
    blur,
    input_in_row,
    open_ui,
    press,
    status_text,
    wait_ready,
    wait_saved,
)
from ui_support import (
    BROWSER_TEST,
    events_by,
    one_page,
    only_view,
    segment_info,
    serving,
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
)
from terrainlog.label_ui.page import BAND_SHARE
from terrainlog.label_ui.queue import SegmentQueue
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
    with serving(store, kind="contact") as running:
        yield running


@pytest.fixture(scope="module")
def page(app: LabelApp, chromium: Any) -> Iterator[Any]:
    with one_page(app, chromium, author="uma") as opened:
        yield opened


@pytest.fixture
def view(app: LabelApp, page: Any) -> ClientView:
    return only_view(app, page)


MODEL_BANDS = """() => {
  const s = document.getElementById('tl-sync');
  function mode(c, xs, y) {  // the commonest colour at xs (a signal or grid line may cross)
    const seen = {};
    xs.forEach(x => {
      const p = c.ctx.getImageData(Math.round(x), Math.round(y), 1, 1).data;
      const k = [p[0], p[1], p[2], p[3]].join(',');
      seen[k] = (seen[k] || 0) + 1;
    });
    return Object.entries(seen).sort((a, b) => b[1] - a[1])[0][0].split(',').map(Number);
  }
  return s.dataset.plots.split(',').map(id => {
    const c = window.__viserTestpoints.uplots[id].chart;
    const b = c.__tlBands, px = window.devicePixelRatio || 1;
    const lo = c.valToPos(b.lo, 'x', true), hi = c.valToPos(b.hi, 'x', true);
    const y = (b.top + b.height / 2) * px;
    const inside = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8].map(f => lo + f * (hi - lo));
    const after = [8, 11, 14, 17, 20].map(d => hi + d * px);
    return [b.colour, b.conf, b.height / c.bbox.height * px, mode(c, inside, y), mode(c, after, y)];
  });
}"""


def test_a_models_suggestion_colours_the_plots_and_the_path(
    app: LabelApp, page: Any, view: ClientView
) -> None:
    segment = shown_segment(page)
    label, confidence = app.queue.suggestions[segment]
    rgb = app.colours[label]
    colour = "rgba({},{},{},0.8)".format(*rgb)
    bands = wait_for(
        lambda: (b := page.evaluate(MODEL_BANDS)) and all(r[0] == colour for r in b) and b,
        what="every plot's model strip in the suggested terrain's colour",
    )
    assert len(bands) >= 2
    alpha = 0.8 + 0.2 * 0.12  # the strip over the segment's grey shading, on a clear canvas
    painted = [*((0.8 * c + 0.2 * 0.12 * 90) / alpha for c in rgb), 255 * alpha]
    for _colour, sure, share, inside, after in bands:
        assert abs(sure - confidence) < 1e-9
        assert abs(share - BAND_SHARE * confidence) < 0.02  # as tall as the model is sure
        assert all(abs(a - b) <= 8 for a, b in zip(inside, painted, strict=True)), inside
        assert any(abs(a - b) > 40 for a, b in zip(after, painted, strict=True)), after
    assert f"model suggests {label} ({confidence:.2f})" in page.inner_text("body")
    wait_for(
        lambda: segment in view.path_panel.marker_looks, what="the path's markers, after the plots"
    )
    others = [s for s in view.path_panel.marker_looks if s != segment and s not in app.queue.labels]
    assert others
    for other in others:  # unlabelled markers: the suggestion, pale and small
        hint, sure = app.queue.suggestions[other]
        assert view.path_panel.marker_looks[other] == (
            suggestion_colour(app.colours[hint], sure),
            SUGGESTED_SCALE,
        )
        assert view.path_panel.marker_looks[other][0] != UNLABELLED
    assert view.path_panel.marker_looks[segment][1] == 2.5  # the shown one: large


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
    in_view = set(view.order_ids)  # a stance two detectors found is in it once
    same = [
        r
        for r in app.queue.of_log(shown.log_id)
        if r.member == shown.member and r.segment_id in in_view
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
    hit.wait_for(timeout=30_000)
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


def test_the_attributes_a_model_estimated_are_in_the_segment_info(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    segment = shown_segment(page)
    assert " · model: " in segment_info(page)
    wanted = list(app.session.taxonomy.attributes.values())
    assert wanted  # the simulated store's taxonomy has numeric attributes
    estimated = {a.name: a.minimum + 0.37 * (a.maximum - a.minimum) for a in wanted}
    event = LabelEvent(
        segment, "gravel", "model:r2", origin="model:r2", confidence=0.83, attributes=estimated
    )
    commit_events(Store.open(store), [event])  # as `terrainlog predict` writes them
    expected = "model: gravel (0.83)" + "".join(
        f" · {name} {value:.2f}" for name, value in sorted(estimated.items())
    )
    wait_for(lambda: expected in segment_info(page), what=f"{expected!r} in the segment info")
    unestimated = next(s for s in app.queue.suggestions if s not in app.queue.estimates)
    view.open_segment(unestimated)
    wait_for(lambda: shown_segment(page) == unestimated, what="a segment without estimates")
    assert " · model: " in segment_info(page)
    assert not any(f"{name} " in segment_info(page).split("model:")[1] for name in estimated)


SCENE_CENTRE = """() => {
  const canvases = [...document.querySelectorAll('canvas')].filter(c => !c.closest('.u-wrap'));
  const scene = canvases.sort((a, b) => b.width * b.height - a.width * a.height)[0];
  const copy = document.createElement('canvas');  // the 3D view keeps its drawing buffer
  copy.width = scene.width;
  copy.height = scene.height;
  const ctx = copy.getContext('2d');
  ctx.drawImage(scene, 0, 0);
  const d = ctx.getImageData(Math.floor(scene.width / 2) - 2, Math.floor(scene.height / 2) - 2,
    5, 5).data;
  const mean = [0, 0, 0];
  for (let i = 0; i < d.length; i += 4) for (let k = 0; k < 3; k++) mean[k] += d[i + k] / 25;
  return mean;
}"""


def tint_likeness(pixel: Sequence[float], colour: Sequence[float]) -> float:
    """How alike two colours' hues are, whatever their lightness: the cosine of their
    differences from their own grey (1: the same hue; lighting and paleness change the
    length, not the direction)."""
    a = np.asarray(pixel, dtype=float) - np.mean(pixel)
    b = np.asarray(colour, dtype=float) - np.mean(colour)
    norm = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b) / norm if norm > 0 else 0.0


def wait_for_centre_tint(
    page: Any, view: ClientView, segment: str, colour: Sequence[float], what: str
) -> None:
    """Wait until the canvas centre has `colour`'s hue; on a timeout say what the page drew
    and what the server last sent for the marker (to tell a server bug from a slow draw)."""
    drawn: list[Any] = []

    def tinted() -> bool:
        drawn[:] = [page.evaluate(SCENE_CENTRE)]
        return tint_likeness(drawn[0], colour) > 0.9

    try:
        wait_for(tinted, timeout_s=30.0, what=what)
    except AssertionError as exc:
        sent = view.path_panel.marker_looks.get(segment)
        raise AssertionError(f"{exc}: drawn {drawn}, sent {sent}, wanted {tuple(colour)}") from None


def test_the_shown_segments_marker_in_the_3d_view_takes_its_labels_colour(
    app: LabelApp, page: Any, view: ClientView, store: Path
) -> None:
    """Read out of the page's WebGL canvas: the camera looks at the shown segment's marker
    (the canvas centre), pale in the model's colour, then in the colour of the label."""
    input_in_row(page, "Label and next").uncheck()  # the labelled segment stays shown
    blur(page)
    segment = shown_segment(page)
    hint, _sure = app.queue.suggestions[segment]
    # a confident model, as `terrainlog predict` writes it: a model that is barely sure
    # pales its colour nearly to white (confidence 0.15 drew (222, 215, 218) for a hint of
    # (140, 86, 75)), whose hue is within the canvas's rounding and lighting noise
    sure = LabelEvent(segment, hint, "model:r3", origin="model:r3", confidence=0.95)
    commit_events(Store.open(store), [sure])
    wait_for(
        lambda: app.queue.suggestions.get(segment) == (hint, 0.95),
        timeout_s=30.0,
        what="the confident suggestion in the queue",
    )
    suggested = app.colours[hint]
    # the camera stays put for a segment near the one it looks at (CAMERA_KEEP_M), so after
    # the earlier tests' moves the centre may show a neighbour's marker of the same hint:
    # have the camera look at this one before reading the centre
    with view.lock:
        view.path_panel._looking_at = None
        view.path_panel.update(app.queue.row(segment))
    wait_for(
        lambda: (view.path_panel._looking_at or ("", "", ""))[2] == app.queue.row(segment).log_id,
        timeout_s=30.0,
        what="the camera to look at the shown segment",
    )
    wait_for_centre_tint(
        page, view, segment, suggested, f"the shown marker in the model's colour ({hint})"
    )
    terrain = min(app.terrains[:9], key=lambda t: tint_likeness(app.colours[t], suggested))
    assert tint_likeness(app.colours[terrain], suggested) < 0.5
    press(page, str(app.terrains.index(terrain) + 1))
    wait_saved(page, terrain)
    assert shown_segment(page) == segment
    wait_for_centre_tint(
        page,
        view,
        segment,
        app.colours[terrain],
        f"the shown marker in the label's colour ({terrain})",
    )
    press(page, "u")  # undo: the model's colour again
    wait_saved(page, "undo")
    wait_for_centre_tint(
        page, view, segment, suggested, "the shown marker back in the model's colour after undo"
    )
    input_in_row(page, "Label and next").check()
    blur(page)


def test_a_key_whose_action_fails_is_answered_and_said(
    page: Any, view: ClientView, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A key's action that raises (a planted failure of "next segment") still gets its
    answer: the page does not wait for good, the status line says what failed, and the
    next key acts (the soak once froze a page this way: a press never answered)."""
    shown = shown_segment(page)

    def broken(_way: int) -> None:
        raise RuntimeError("planted failure")

    monkeypatch.setattr(view.segment_panel, "step", broken)
    press(page, "n")
    wait_ready(page, timeout_s=30.0)  # answered: keys act again
    wait_for(
        lambda: "Not done: RuntimeError: planted failure" in status_text(page),
        timeout_s=30.0,
        what="the failure on the status line",
    )
    assert shown_segment(page) == shown
    monkeypatch.undo()
    press(page, "n")
    wait_for(lambda: shown_segment(page) != shown, timeout_s=30.0, what="the next segment")
