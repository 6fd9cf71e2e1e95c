"""A page that has labelled everything in its view says so over the plots, and the segment it
then shows for review is never one another labeller has open: the 30-minute soak found two
labellers on one segment (188 segments by two) once the work ran out, because the page fell
back to the plain next segment, held or not."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from harness import open_ui, press, wait_saved
from ui_support import (
    BROWSER_TEST,
    events_by,
    serving,
    shown_segment,
    ten_signal_store,
    wait_for,
    wait_for_clients,
)

from terrainlog.label_ui.app import LabelApp
from terrainlog.label_ui.panels.segment import NOTHING_LEFT

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ten_signal_store(tmp_path_factory, "ui-finished")


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    with serving(store, kind="window") as running:
        yield running


def test_nothing_left_is_said_and_a_held_segment_is_never_the_one_shown(
    app: LabelApp, chromium: Any, store: Path
) -> None:
    total = len(app.queue)
    assert 5 <= total <= 40  # a view one labeller finishes in a few dozen keys
    bob = open_ui(chromium, app.url, author="bob")
    wait_for_clients(app, 1)
    held = shown_segment(bob)  # bob's page holds the segment it shows
    ann = open_ui(chromium, app.url, author="ann")
    wait_for_clients(app, 2)
    seen = []
    for _ in range(total + 3):
        if NOTHING_LEFT in ann.inner_text("body"):
            break
        seen.append(shown_segment(ann))
        press(ann, "1")
        wait_saved(ann, "Saved")
    else:
        pytest.fail(f"no '{NOTHING_LEFT}' after {total + 3} labels")
    assert held not in seen and len(set(seen)) == len(seen) == total - 1
    for _ in range(3):  # labelling on, for review: still never bob's segment
        assert shown_segment(ann) != held
        press(ann, "1")
        wait_saved(ann, "Saved")
        wait_for(lambda: NOTHING_LEFT in ann.inner_text("body"), what="the alert again")
    assert shown_segment(ann) != held
    assert held not in {e["segment_id"] for e in events_by(store, "ann")}
    ann.close()
    bob.close()
