"""Two labellers on one server press terrain keys in the same frame, round after round
(issue 23): both pages move on every time and every press is recorded once.

Before the server's notifier, each page's label thread held its own page's lock and, to
redraw the other page, waited for the other's: both pages said "Saved" and stayed at
"◌ drawing… keys wait" for good, and the server ignored SIGTERM.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import ingest_cli
from harness import LabelServer, generation, open_ui, wait_ready
from ui_support import BROWSER_TEST, events_by, shown_segment

from terrainlog.simulate import simulate

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST
ROUNDS = 20


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60 s simulated hexapod log: about 70 patches, enough for 2 x ROUNDS labels."""
    out = tmp_path_factory.mktemp("together")
    log = simulate(out, robot="hexapod", duration_s=60.0, seed=5)
    root = out / "store"
    assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(root)) == 0
    return root


@pytest.fixture(scope="module")
def server(store: Path) -> Iterator[LabelServer]:
    with LabelServer(store, "--segments", "patch") as running:
        yield running


def press_at(page: Any, key: str, at_ms: float) -> None:
    """Dispatch a keydown of `key` in `page` at wall-clock time `at_ms` (Date.now()): two
    pages of one browser given one time press in the same frame."""
    page.evaluate(
        """([key, at]) => setTimeout(() => document.documentElement.dispatchEvent(
             new KeyboardEvent('keydown', {key, bubbles: true})), Math.max(0, at - Date.now()))""",
        [key, at_ms],
    )


def test_two_labellers_pressing_in_the_same_frame_both_move_on_every_time(
    server: LabelServer, chromium: Any, store: Path
) -> None:
    ann = open_ui(chromium, server.url, author="ann")
    bob = open_ui(chromium, server.url, author="bob")
    pressed: dict[str, list[str]] = {"ann": [], "bob": []}
    for round_ in range(ROUNDS):
        wait_ready(ann)
        wait_ready(bob)
        before = {"ann": generation(ann), "bob": generation(bob)}
        shown = {"ann": shown_segment(ann), "bob": shown_segment(bob)}
        assert shown["ann"] != shown["bob"], f"round {round_}: one segment for both"
        at = float(ann.evaluate("() => Date.now()")) + 150
        press_at(ann, "1", at)
        press_at(bob, "3", at)
        for name, page in (("ann", ann), ("bob", bob)):
            try:  # moved on: a new segment drawn and acknowledged
                wait_ready(page, timeout_s=30, after=before[name])
                deadline = time.monotonic() + 30
                while shown_segment(page) == shown[name] and time.monotonic() < deadline:
                    wait_ready(page, timeout_s=30)
                    time.sleep(0.05)
            except Exception as exc:
                state = page.evaluate("() => JSON.stringify(window.__tl)")
                raise AssertionError(
                    f"round {round_}: {name}'s page did not move on; page state {state}"
                ) from exc
            assert shown_segment(page) != shown[name], f"round {round_}: {name} stayed"
            pressed[name].append(shown[name])
    ann.close()
    bob.close()
    for name, terrain in (("ann", "asphalt"), ("bob", "ice")):
        events = events_by(store, name)
        found = [e["segment_id"] for e in events]
        assert found == pressed[name], json.dumps({"pressed": pressed[name], "found": found})
        assert {e["label"] for e in events} == {terrain}
    assert not set(pressed["ann"]) & set(pressed["bob"])  # never one segment for both
