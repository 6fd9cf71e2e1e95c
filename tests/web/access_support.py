"""Helpers for the UI access tests: a store to serve, and a raw viser client that labels.

`RawClient` speaks viser's wire protocol with the `websockets` package, as the script in
issue 11 did: it connects (with whatever Origin, Host and token a test gives), says it
has a camera (viser counts a client connected after its first camera message), waits for
the panels, types an author and presses a terrain button. With the UI's own origin and
token it labels a segment; every test that is refused shows that the same client, from
a foreign page or without the token, does not.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import msgspec
import pyarrow.compute as pc
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

from terrainlog.label_ui.app import LabelApp
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.views import LogViews
from terrainlog.labels.events import read_events
from terrainlog.store import Store

__all__ = ["RawClient", "human_events", "make_store", "serve_app"]

SUBPROTOCOL = f"viser-v{viser.__version__}"
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, 0.0, 3.0),
    "fov": 1.3,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 800,
    "image_width": 1200,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
}


def make_store(out: Path) -> Path:
    """A store with one simulated 20 s hexapod log, ingested through the CLI."""
    from conftest import simulated_store

    return simulated_store(out)


@contextmanager
def serve_app(store: Path, **options: Any) -> Iterator[LabelApp]:
    """`LabelApp` on a free port over the store's patches, stopped afterwards."""
    opened = Store.open(store)
    app = LabelApp(
        LabelSession(opened, SegmentQueue.open(opened, kind="patch")),
        LogViews(opened),
        port=0,
        **options,
    )
    try:
        yield app
    finally:
        app.stop()


def human_events(store: Path) -> list[dict[str, Any]]:
    events = read_events(Store.open(store))
    return events.filter(pc.equal(events.column("origin"), "human")).to_pylist()


def _decode_window(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server→client frame (zstd msgpack after two lengths)."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], size)
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


class RawClient:
    """One raw WebSocket connection to a viser server, opened in the constructor."""

    def __init__(self, ws_url: str, *, origin: str | None = None, host: str | None = None) -> None:
        """`host` sends that Host header (the socket still goes to ws_url's address)."""
        parts = urlsplit(ws_url)
        sock = socket.create_connection((parts.hostname, parts.port), timeout=10)
        target = ws_url if host is None else ws_url.replace(parts.netloc, host, 1)
        self.connection: ClientConnection = connect(
            target,
            sock=sock,
            origin=origin,  # type: ignore[arg-type]
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            open_timeout=10,
        )
        self.widgets: dict[str, str] = {}  # label → uuid of each GUI input seen

    def close(self) -> None:
        self.connection.close()

    def send(self, message: dict[str, Any]) -> None:
        self.connection.send(msgspec.msgpack.encode(message))

    def wait_for(self, *labels: str, timeout_s: float = 30.0) -> None:
        """Read the server's messages until widgets with these labels exist."""
        self.send(CAMERA)
        deadline = time.monotonic() + timeout_s
        while not all(label in self.widgets for label in labels):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no widgets {labels} within {timeout_s} s")
            try:
                frame = self.connection.recv(timeout=left)
            except TimeoutError:
                continue
            if isinstance(frame, bytes):
                self._note_widgets(_decode_window(frame))

    def _note_widgets(self, messages: list[dict[str, Any]]) -> None:
        for message in messages:
            label = (message.get("props") or {}).get("label")
            if message["type"].startswith("Gui") and label and "uuid" in message:
                self.widgets[str(label)] = str(message["uuid"])

    def set_value(self, label: str, value: Any) -> None:
        uuid = self.widgets[label]
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def label_first_segment(self, author: str, button: str = "asphalt [1]") -> None:
        """Type `author`, press `button`: what the page's hotkey would do."""
        self.wait_for("Author", button)
        self.set_value("Author", author)
        time.sleep(0.2)
        self.set_value(button, True)


def wait_for_event(store: Path, author: str, timeout_s: float = 30.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = [e for e in human_events(store) if e["author"] == author]
        if found:
            return found[0]
        time.sleep(0.1)
    raise AssertionError(f"no event by {author} within {timeout_s} s")
