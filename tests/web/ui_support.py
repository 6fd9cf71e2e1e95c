"""What the browser tests of the labelling UI share: their marks, a simulated store, the
segment a page shows, a person's label events, and waiting for a condition (the fixtures
are in ui_fixtures.py)."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from conftest import ingest_cli
from harness import chromium_path

from terrainlog.labels.events import read_events
from terrainlog.simulate import simulate
from terrainlog.store import Store

__all__ = [
    "BROWSER_TEST",
    "events_by",
    "segment_info",
    "shown_segment",
    "simulated_store",
    "wait_for",
]

BROWSER_TEST = [  # a browser test module's `pytestmark`
    pytest.mark.browser,
    pytest.mark.skipif(
        chromium_path() is None, reason="needs chromium (apt-get install -y chromium)"
    ),
]


def simulated_store(factory: pytest.TempPathFactory, name: str) -> Path:
    """A store holding a 20 s SYNTHETIC hexapod log (patches, windows and contacts)."""
    out = factory.mktemp(name)
    log = simulate(out, robot="hexapod", duration_s=20.0, seed=3, source_labels=False)
    root = out / "store"
    assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(root)) == 0
    return root


def events_by(store: Path, author: str) -> list[dict[str, Any]]:
    """`author`'s label events, oldest first."""
    events = read_events(Store.open(store))
    mine = events.filter(pc.equal(events.column("author"), author))
    return mine.sort_by([("time", "ascending"), ("event_id", "ascending")]).to_pylist()


def segment_info(page: Any) -> str:
    return str(page.locator("text=/segment [0-9a-f]{16}/").first.inner_text())


def shown_segment(page: Any) -> str:
    """The id of the segment the page shows."""
    text = segment_info(page)
    found = re.search(r"segment ([0-9a-f]{16})", text)
    assert found, text
    return found.group(1)


def wait_for(predicate: Any, timeout_s: float = 20.0, what: str = "condition") -> Any:
    """`predicate()`'s first true value within `timeout_s`, else an AssertionError."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"{what} not met within {timeout_s} s")
