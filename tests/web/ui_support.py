"""What the browser tests of the labelling UI share: their marks, a simulated store, the
segment a page shows, a person's label events, and waiting for a condition (the fixtures
are in ui_fixtures.py)."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pytest
from conftest import ingest_cli
from conftest import simulated_store as hexapod_store
from harness import chromium_path, open_ui, wait_ready

from terrainlog.label_ui.app import ClientView, LabelApp, wait_for_clients
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.views import LogViews
from terrainlog.labels.events import read_events
from terrainlog.store import Store

__all__ = [
    "BROWSER_TEST",
    "events_by",
    "one_page",
    "only_view",
    "segment_info",
    "serving",
    "shown_segment",
    "simulated_store",
    "ten_signal_store",
    "wait_for",
]

BROWSER_TEST = [  # a browser test module's `pytestmark`
    pytest.mark.browser,
    pytest.mark.skipif(
        chromium_path() is None, reason="needs chromium (apt-get install -y chromium)"
    ),
]


@contextmanager
def serving(store: Path, kind: str) -> Iterator[LabelApp]:
    """A label server on `store`'s segments of `kind`, on a free port; stopped after."""
    opened = Store.open(store)
    running = LabelApp(
        LabelSession(opened, SegmentQueue.open(opened, kind=kind)),
        LogViews(opened),
        port=0,  # the server binds a free one itself (a port probed first can be taken)
    )
    try:
        yield running
    finally:
        running.stop()


@contextmanager
def one_page(app: LabelApp, chromium: Any, author: str) -> Iterator[Any]:
    """The one page of a module's server, opened as `author`, once the server knows the
    author; closed after."""
    opened = open_ui(chromium, app.url, author=author)
    wait_for_clients(app, 1)
    wait_for(
        lambda: [view.author_name() for view in app.clients()] == [author],
        what=f"the server knowing author {author!r}",
    )
    yield opened
    opened.close()


def only_view(app: LabelApp, page: Any, timeout_s: float = 20.0) -> ClientView:
    """The server's view of the module's one page, once the page is ready for keys."""
    wait_ready(page, timeout_s=timeout_s)
    (only,) = app.clients()
    return only


def simulated_store(factory: pytest.TempPathFactory, name: str) -> Path:
    """A store holding a 20 s SYNTHETIC hexapod log (patches, windows and contacts)."""
    return hexapod_store(factory.mktemp(name))


# Ten one-field signals, each a plot of its own (channel and unit apart): (channel, field, unit)
TEN_SIGNALS = (
    ("imu", "linear_acceleration.x", "m/s^2"),
    ("imu", "angular_velocity.z", "rad/s"),
    ("wheels", "left.current", "A"),
    ("wheels", "left.linear_speed", "m/s"),
    ("wrench", "lf.force.z", "N"),
    ("joints", "lf_knee.position", "rad"),
    ("joints", "lf_knee.effort", "N*m"),
    ("taxels", "lf.normal_0", "N"),
    ("leg_accel", "lf.z", "m/s^2"),
    ("travel", "distance", "m"),
)


def ten_signal_store(factory: pytest.TempPathFactory | Path, name: str) -> Path:
    """A store of one 40 s CSV log of `TEN_SIGNALS` at 100 Hz, cut into 2 s windows."""
    out = factory / name if isinstance(factory, Path) else factory.mktemp(name)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    t = np.arange(4000) / 100.0
    columns = [np.sin(t * (0.5 + i)) + 0.1 * i for i in range(len(TEN_SIGNALS))]
    header = "time," + ",".join(f"s{i}" for i in range(len(TEN_SIGNALS)))
    np.savetxt(
        runs / "ten_01.csv",
        np.column_stack([t, *columns]),
        fmt="%.5f",
        delimiter=",",
        header=header,
        comments="",
    )
    channels: dict[str, list[str]] = {}
    for i, (channel, field, unit) in enumerate(TEN_SIGNALS):
        channels.setdefault(channel, []).append(f"      {field}: {{column: s{i}, unit: '{unit}'}}")
    lines = [
        "name: ui-ten-signals",
        "robot: test",
        "description: ten one-field signals at 100 Hz (label UI layout tests)",
        "format: csv",
        "rate_hz: 100",
        "csv:",
        "  files:",
        "    ten:",
        "      pattern: 'ten_(?P<run>\\d+)\\.csv'",
        "      required: true",
        "      time: {column: time, unit: s}",
        "channels:",
    ]
    for channel, fields in channels.items():
        lines += [f"  {channel}:", "    from: {file: ten}", "    fields:", *fields]
    lines += ["segments:", "  - kind: window", "    length_s: 2.0", "    stride_s: 2.0"]
    profile = out / "ten-signals.yaml"
    profile.write_text("\n".join(lines) + "\n")
    root = out / "store"
    assert ingest_cli(str(runs), "--profile", str(profile), "--store", str(root)) == 0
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
