"""Undo in a real chromium at 1600x1000, on a 40 s log cut into 2 s windows.

- Across a restart: ann labels two windows, bob (on another server) relabels the first of
  them; the server stops and a new one (a new `LabelApp`: new queue, session and views,
  nothing of the old pages' history; in this process, which spares the default suite two
  interpreter starts) serves the same port. ann's page reconnects and says what ann saved
  last, not "Nothing saved yet"; U undoes ann's last label, then says the first one is
  bob's now and leaves it, then finds nothing more of ann's: bob's labels are never
  touched.
- A review: a reviewer settles a disagreement with one key, U undoes the review (the status
  line says what was undone), the disagreement is open again in the page and in
  `terrainlog labels agreement`, which prints each pair's kappa.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import (
    blur,
    free_port,
    generation,
    input_in_row,
    open_ui,
    press,
    wait_ready,
    wait_saved,
)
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

from terrainlog.cli import main
from terrainlog.label_ui.app import LabelApp
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.views import LogViews
from terrainlog.labels.agreement import disagreements
from terrainlog.labels.current import resolve
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.labels.taxonomy import ensure_taxonomy
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST
WAIT_S = 60.0  # generous: a loaded machine draws slowly
TOKEN = "a-fixed-token-for-the-undo-restart-test"


def windows(store: Path) -> list[str]:
    table = Store.open(store).segments_table()
    rows = table.filter(pc.equal(table.column("kind"), "window")).to_pylist()
    return [r["segment_id"] for r in sorted(rows, key=lambda r: r["start_index"])]


def labels_now(store: Path) -> dict[str, str]:
    rows = resolve(read_events(Store.open(store)), "latest").to_pylist()
    return {r["segment_id"]: r["label"] for r in rows}


def status_says(page: Any, *parts: str) -> str:
    """The status line, once it contains every one of `parts` (the first one found it)."""

    def found() -> str | None:
        try:
            text = str(page.get_by_text(parts[0], exact=False).last.inner_text(timeout=1000))
        except Exception:  # not there (yet), or the page is redrawing its controls
            return None
        return text if all(p in text for p in parts) else None

    shown: str = wait_for(found, timeout_s=WAIT_S, what=f"the status line saying {parts}")
    return shown


def started(store: Path, port: int) -> LabelApp:
    """A label server on `store`'s windows at `port`, as `terrainlog label` starts one."""

    def start() -> LabelApp | None:
        opened = Store.open(store)
        session = LabelSession(opened, SegmentQueue.open(opened, kind="window"))
        try:
            app = LabelApp(session, LogViews(opened), port=port, token=TOKEN)
        except OSError:  # the stopped server's port not free yet: again
            return None
        if app.server.get_port() != port:  # viser moved on to another port: again
            app.stop()
            return None
        return app

    running: LabelApp = wait_for(start, timeout_s=WAIT_S, what="the server started")
    return running


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return window_store(tmp_path_factory, "ui-undo")


def test_after_a_restart_undo_goes_on_with_the_authors_own_actions_only(
    store: Path, chromium: Any
) -> None:
    names = list(ensure_taxonomy(Store.open(store)).terrains)
    server = started(store, free_port())
    try:
        page = open_ui(chromium, server.url + "&author=ann")
        assert input_in_row(page, "Author").input_value() == "ann"
        first = shown_segment(page)
        wait_ready(page, timeout_s=WAIT_S)  # press waits 20 s at most
        press(page, "1")
        wait_saved(page, names[0], timeout_s=WAIT_S)
        wait_for(lambda: shown_segment(page) != first, timeout_s=WAIT_S, what="on to the next")
        wait_ready(page, timeout_s=WAIT_S)
        second = shown_segment(page)
        wait_ready(page, timeout_s=WAIT_S)  # press waits 20 s at most
        press(page, "2")
        wait_saved(page, names[1], timeout_s=WAIT_S)
        wait_ready(page, timeout_s=WAIT_S)
        others = [w for w in windows(store) if w not in (first, second)]
        bob = [LabelEvent(first, names[2], "bob"), LabelEvent(others[-1], names[3], "bob")]
        commit_events(Store.open(store), bob)  # bob, on another server
        bob_before = events_by(store, "bob")

        before = generation(page)
        server.stop()  # the page loses its server, and the server every page's history
        server = started(store, server.server.get_port())
        wait_ready(page, timeout_s=WAIT_S, after=before)  # the restarted server answered
        wait_for(
            lambda: input_in_row(page, "Author").input_value() == "ann",
            timeout_s=WAIT_S,
            what="the page reconnected with its author",
        )
        last = status_says(page, "Last saved by ann", "U undoes it")
        assert f"labelled {names[1]} {second}" in last, last
        assert "Nothing saved yet" not in last, last

        wait_ready(page, timeout_s=WAIT_S)  # press waits 20 s at most
        press(page, "u")  # ann's last action, from before the restart
        undone = status_says(page, "Saved: undo of", second)
        assert "back to unlabelled" in undone, undone
        wait_for(lambda: second not in labels_now(store), what="the second label undone")
        wait_ready(page, timeout_s=WAIT_S)
        press(page, "u")  # ann's first: bob relabelled it since
        kept = status_says(page, "Nothing to undo in", first, "bob")
        assert "labels stay" in kept, kept
        wait_ready(page, timeout_s=WAIT_S)
        press(page, "u")
        status_says(page, "Nothing of ann's to undo")
        page.close()
    finally:
        server.stop()
    now = labels_now(store)
    assert (now[first], now[others[-1]]) == (names[2], names[3])  # bob's labels stand
    assert second not in now
    assert events_by(store, "bob") == bob_before  # nothing of bob's undone or added
    ann = events_by(store, "ann")
    assert [(e["segment_id"], e["label"]) for e in ann] == [
        (first, names[0]),
        (second, names[1]),
        (second, None),
    ]
    assert ann[-1]["note"] == f"undo of {ann[1]['event_id']}"


PAGE_REVIEW = """() => {
  const table = document.querySelector('.tl-agreement');
  return table ? {open: Number(table.dataset.open), settled: Number(table.dataset.settled)}
               : null;
}"""


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    with serving(store, kind="window") as running:
        yield running


def test_a_settled_disagreement_is_undone_with_one_key(
    app: LabelApp, chromium: Any, store: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names, ids = list(ensure_taxonomy(Store.open(store)).terrains), windows(store)
    disputed = ids[5]
    commit_events(
        Store.open(store),
        [LabelEvent(disputed, names[0], "cy"), LabelEvent(disputed, names[4], "dee")],
    )
    wait_for(lambda: disputed in app.queue.conflicts, timeout_s=WAIT_S, what="the poll")
    with one_page(app, chromium, author="rev") as page:
        view = only_view(app, page, timeout_s=WAIT_S)
        input_in_row(page, "Reviewer mode").click()
        blur(page)
        wait_for(lambda: view.review_panel.active, timeout_s=WAIT_S, what="reviewer mode")
        open_before = {d.segment_id for d in disagreements(read_events(Store.open(store)))}
        assert disputed in open_before
        view.open_segment(disputed)
        wait_for(lambda: shown_segment(page) == disputed, timeout_s=WAIT_S, what="opened")
        page.locator(".tl-review", has_text="This segment").wait_for(timeout=60_000)
        shown = wait_for(
            lambda: (r := page.evaluate(PAGE_REVIEW)) and r["open"] == len(open_before) and r,
            timeout_s=WAIT_S,
            what="the page's figures",
        )
        wait_ready(page, timeout_s=WAIT_S)  # press waits 20 s at most
        press(page, "3")  # settles: a review event
        wait_saved(page, f"settled segment {disputed[:10]} → {names[2]}", timeout_s=WAIT_S)
        wait_for(lambda: labels_now(store).get(disputed) == names[2], what="the review decides")
        wait_for(
            lambda: (r := page.evaluate(PAGE_REVIEW)) and r["settled"] == shown["settled"] + 1,
            timeout_s=WAIT_S,
            what="settled in the page",
        )
        wait_ready(page, timeout_s=WAIT_S)
        press(page, "u")  # one key takes the review back
        undone = status_says(page, "Saved: undo of settled", disputed, names[2])
        assert f"back to {names[4]}" in undone, undone  # dee's, the latest before it
        wait_for(lambda: labels_now(store).get(disputed) == names[4], what="undone in store")
        again = wait_for(
            lambda: (r := page.evaluate(PAGE_REVIEW)) and r == shown and r,
            timeout_s=WAIT_S,
            what="the disagreement open again in the page",
        )
        assert again == shown
    rev = [e for e in events_by(store, "rev") if e["segment_id"] == disputed]
    assert [(e["origin"], e["label"]) for e in rev] == [
        ("review", names[2]),
        ("review", names[4]),
    ]
    assert rev[1]["note"] == f"undo of {rev[0]['event_id']}"
    assert disputed in {d.segment_id for d in disagreements(read_events(Store.open(store)))}
    capsys.readouterr()
    assert main(["labels", "agreement", "--store", str(store)]) == 0
    printed = capsys.readouterr().out
    assert main(["labels", "agreement", "--store", str(store), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    pair = next(p for p in figures["pairs"] if p["authors"] == ["cy", "dee"])
    assert pair["segments"] == 1 and pair["agree"] == 0
    assert "kappa" in printed and "cy / dee" in printed, printed
    line = next(x for x in printed.splitlines() if "cy / dee" in x)
    assert line.split()[-1] == ("-" if pair["kappa"] is None else f"{pair['kappa']:.3f}"), line
    assert figures["disagreements"] >= 1 and figures["settled"] == shown["settled"]
