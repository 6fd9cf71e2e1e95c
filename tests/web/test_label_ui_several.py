"""Several labellers in real chromium pages: two servers on one store never send two people
to the same segment; a conflicting label is shown, kept and ordered first; the author
survives a server restart."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import (
    LabelServer,
    blur,
    choose,
    generation,
    input_in_row,
    open_ui,
    press,
    wait_ready,
    wait_saved,
)
from ui_support import BROWSER_TEST, segment_info, shown_segment, wait_for

from terrainlog.label_ui.claims import LEASE_S, SETTLE_S, ClaimBook
from terrainlog.labels.events import read_events
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium, store, server
pytestmark = BROWSER_TEST
TOKEN = "a-fixed-token-for-the-restart-test"


def human_events(store: Path) -> list[dict[str, Any]]:
    events = read_events(Store.open(store))
    human = events.filter(pc.equal(events.column("origin"), "human"))
    return human.sort_by([("time", "ascending"), ("event_id", "ascending")]).to_pylist()


def test_two_labellers_on_two_servers_never_label_the_same_segment(
    store: Path, chromium: Any
) -> None:
    with (
        LabelServer(store, "--segments", "patch") as first,
        LabelServer(store, "--segments", "patch") as second,
    ):
        ann = open_ui(chromium, first.url, author="ann")
        bob = open_ui(chromium, second.url, author="bob")
        assert shown_segment(ann) != shown_segment(bob)  # each page holds its own segment
        assert len(ClaimBook(store).others("nobody")) == 2  # live claims
        for _ in range(5):  # both label as fast as their pages let them
            press(ann, "1")
            press(bob, "3")
            wait_saved(ann, "asphalt")
            wait_saved(bob, "ice")
        # the last keys answered (committed, moved on): the status line still read "Saved"
        # from the round before, so wait_saved alone may return before the servers stop
        wait_ready(ann)
        wait_ready(bob)
        ann.close()
        bob.close()
    events = human_events(store)
    by_ann = {e["segment_id"] for e in events if e["author"] == "ann"}
    by_bob = {e["segment_id"] for e in events if e["author"] == "bob"}
    assert len(by_ann) == 5 and len(by_bob) == 5
    assert not by_ann & by_bob
    # released on disconnect and stop, after lingering long enough for every server to see
    # the labels just saved: the claims of segments shown, not labelled, lapse after
    # SETTLE_S; those of labelled segments linger up to a lease, marked with the label's time
    wait_for(
        lambda: all(c.labelled_at for c in ClaimBook(store).others("nobody").values()),
        SETTLE_S + 5,
        "claims of unlabelled segments lapse",
    )
    lingering = ClaimBook(store).others("nobody")
    assert set(lingering) <= by_ann | by_bob
    assert all(c.expires <= time.time() + LEASE_S for c in lingering.values())


@pytest.mark.slow
def test_a_conflicting_label_is_shown_kept_and_ordered_first(store: Path, chromium: Any) -> None:
    with LabelServer(store, "--segments", "patch") as server:
        cat = open_ui(chromium, server.url, author="cat")
        dan = open_ui(chromium, server.url, author="dan")
        for page in (cat, dan):
            input_in_row(page, "Label and next").uncheck()
            blur(page)
        segment = shown_segment(cat)
        press(cat, "1")
        wait_saved(cat, "asphalt")
        before = generation(dan)
        input_in_row(dan, "Go to segment").fill(segment)  # dan goes there on purpose
        blur(dan)
        wait_ready(dan, after=before)
        assert shown_segment(dan) == segment
        press(dan, "3")
        wait_saved(dan, "ice")
        wait_for(
            lambda: "people disagree: cat asphalt · dan ice" in segment_info(cat),
            what="cat sees it",
        )
        before = generation(dan)
        press(dan, "n")  # dan moves on, releasing the segment
        wait_ready(dan, after=before)
        before = generation(cat)
        choose(cat, "Order", "disagreements")
        wait_ready(cat, after=before)
        assert shown_segment(cat) == segment  # the disagreement first
    events = [e for e in human_events(store) if e["segment_id"] == segment]
    assert sorted((e["author"], e["label"]) for e in events) == [
        ("cat", "asphalt"),
        ("dan", "ice"),
    ]


def test_the_author_survives_a_server_restart(store: Path, chromium: Any) -> None:
    server = LabelServer(store, "--segments", "patch", "--token", TOKEN, "--author", "zed")
    server.start()
    try:
        page = open_ui(chromium, server.url + "&author=eve")
        assert input_in_row(page, "Author").input_value() == "eve"  # the address wins
        press(page, "n")
        wait_ready(page)
        where = shown_segment(page)
        before = generation(page)
        server.kill()  # SIGKILL: the page loses its server
        time.sleep(1.0)
        server = LabelServer(
            store, "--segments", "patch", "--token", TOKEN, "--author", "zed", port=server.port
        )
        server.start()
        wait_for(
            lambda: input_in_row(page, "Author").input_value() == "eve",
            timeout_s=30,
            what="the page reconnected with its author",
        )
        wait_ready(page, timeout_s=30, after=before)  # the restarted server answered
        wait_for(lambda: shown_segment(page) == where, what="back on its segment")
        wait_ready(page)
        assert "author=eve" in page.url
        press(page, "6")
        wait_saved(page, "mud")
        page.reload()  # a reload keeps the name too: it is in the address
        page.get_by_role("button", name="Next [N]").wait_for(timeout=60_000)
        wait_for(lambda: input_in_row(page, "Author").input_value() == "eve", what="reload")
    finally:
        server.stop()
    mud = [e for e in human_events(store) if e["label"] == "mud"]
    assert [(e["author"], e["segment_id"]) for e in mud] == [("eve", where)]
