"""SIGTERM stops `terrainlog label` within seconds whatever its threads do (issue 23).

The server is put in the state a hung one was in: a page has just said "Saved" and its
label thread is blocked on a lock it will never get. Here that lock is the claims' flock
(`STORE/ui/claims/.lock`), held by this test as a hung file system or a stuck process
would: the label is committed, the page's move to the next segment waits for the flock,
the page stays at "◌ drawing… keys wait". Before, SIGTERM left such a server running
(its stop waited for the same lock, and the interpreter for viser's callback threads);
now it exits, and every label the page called saved is in the store.

The bound is a liveness check (10 s, generous on shared cores); the measured time is
printed (`pytest -s`).
"""

from __future__ import annotations

import fcntl
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

from harness import LabelServer, open_ui, press, wait_saved
from ui_support import BROWSER_TEST, events_by, shown_segment, wait_for

from terrainlog.label_ui.claims import claims_folder

pytest_plugins = ["ui_fixtures"]  # chromium, store
pytestmark = BROWSER_TEST
BOUND_S = 10.0


def test_sigterm_stops_a_server_whose_label_thread_is_blocked(store: Path, chromium: Any) -> None:
    server = LabelServer(store, "--segments", "patch")
    server.start()
    try:
        page = open_ui(chromium, server.url, author="sam")
        first = shown_segment(page)
        press(page, "1")
        wait_saved(page, "asphalt")
        wait_for(lambda: shown_segment(page) != first, what="moved on")
        second = shown_segment(page)
        lock_file = Path(str(claims_folder(store))) / ".lock"
        with lock_file.open("a") as held:
            fcntl.flock(held, fcntl.LOCK_EX)  # every claim operation of the server now waits
            press(page, "3")
            wait_saved(page, "ice")  # committed; the move on is stuck on the flock
            time.sleep(1.0)
            assert shown_segment(page) == second  # the page never moved on
            assert server.process is not None
            started = time.monotonic()
            server.process.send_signal(signal.SIGTERM)
            try:
                server.process.wait(timeout=BOUND_S)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"still running {BOUND_S} s after SIGTERM") from None
            took = time.monotonic() - started
            print(f"\nterrainlog label exited {took:.2f} s after SIGTERM (a thread blocked)")
        assert server.process.stdout is not None
        said = server.process.stdout.read()
        assert "stopped after" in said and "claims" in said, said  # it names what was busy
    finally:
        server.stop()
    labels = [(e["segment_id"], e["label"]) for e in events_by(store, "sam")]
    assert labels == [(first, "asphalt"), (second, "ice")]  # nothing "Saved" was lost


def test_sigterm_stops_an_idle_server_with_a_page_open(store: Path, chromium: Any) -> None:
    server = LabelServer(store, "--segments", "patch")
    server.start()
    try:
        page = open_ui(chromium, server.url, author="tia")
        press(page, "2")
        wait_saved(page, "flooring")
        assert server.process is not None
        started = time.monotonic()
        server.process.send_signal(signal.SIGTERM)
        server.process.wait(timeout=BOUND_S)
        print(f"\nterrainlog label exited {time.monotonic() - started:.2f} s after SIGTERM (idle)")
        assert server.process.returncode == 0
    finally:
        server.stop()
    assert [e["label"] for e in events_by(store, "tia")] == ["flooring"]
