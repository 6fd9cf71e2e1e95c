"""Browser test harness for the labelling UI: Debian's chromium driven by Playwright.

Playwright's own browsers are never downloaded (`playwright install` cannot work offline);
the system chromium is launched with `executable_path`. `LabelServer` runs
`terrainlog label` as a real process on a free port, so a test can kill it outright.

    with LabelServer(store, "--segments", "patch") as server, browser() as chromium:
        page = open_ui(chromium, server.url)
        page.keyboard.press("1")
        wait_saved(page)
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import weakref
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "CHROMIUM_FLAGS",
    "LabelServer",
    "blur",
    "browser",
    "choose",
    "chromium_path",
    "close_webgl_notice",
    "free_port",
    "generation",
    "input_in_row",
    "open_ui",
    "press",
    "status_text",
    "wait_author",
    "wait_ready",
    "wait_saved",
    "with_author",
]

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(os.environ.get("TERRAINLOG_WEB_ARTIFACTS", Path(__file__).parent / "artifacts"))


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@contextlib.contextmanager
def browser() -> Iterator[Any]:
    """A headless chromium (the system's), closed afterwards."""
    from playwright.sync_api import sync_playwright

    path = chromium_path()
    if path is None:
        raise RuntimeError("no chromium on PATH: apt-get install -y chromium")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=path, args=CHROMIUM_FLAGS)
        try:
            yield chromium
        finally:
            chromium.close()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class LabelServer:
    """`terrainlog label --store STORE ARGS…` in its own process, serving on a free port."""

    def __init__(self, store: Path, *args: str, port: int | None = None) -> None:
        self.store = store
        self.args = args
        self.port = port or 0  # 0: the server takes a free port, read from what it prints
        self.url = f"http://127.0.0.1:{self.port}"  # until start() reads the printed one
        self.process: subprocess.Popen[str] | None = None
        self.output: list[str] = []

    def start(self, timeout_s: float = 60.0) -> LabelServer:
        command = [sys.executable, "-m", "terrainlog", "label", "--store", str(self.store)]
        command += ["--port", str(self.port), *self.args]
        self.process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        deadline = time.monotonic() + timeout_s
        assert self.process.stdout is not None
        while time.monotonic() < deadline:
            line = self.process.stdout.readline()
            if not line:
                raise RuntimeError("terrainlog label exited:\n" + "".join(self.output))
            self.output.append(line)
            if line.startswith("terrainlog label:") and " at http" in line:
                self.url = line.rsplit(" at ", 1)[1].strip()  # with its token, if any
                self.port = int(self.url.split("://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])
                return self
        raise RuntimeError("terrainlog label did not start:\n" + "".join(self.output))

    def kill(self) -> None:
        """SIGKILL: no clean-up of any kind, as when a machine's process is killed."""
        if self.process and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=10)

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self) -> LabelServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def close_webgl_notice(page: Any) -> None:
    """Headless chromium renders WebGL in software and viser says so; close the notice."""
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL rendering")
    with contextlib.suppress(Exception):
        notice.first.wait_for(timeout=5000)
        notice.first.locator("button").first.click()
        notice.first.wait_for(state="detached", timeout=5000)


def open_ui(
    chromium: Any, url: str, author: str | None = None, width: int = 1600, height: int = 1000
) -> Any:
    """A new page on the UI, loaded, notice closed, as `author` if given.

    The author goes in the page's address (`?author=NAME`, as a labeller's bookmark), not
    typed into the field: the page sends the name with each acknowledgement, and the server
    takes it before it counts the page as ready for keys, so a key pressed once the page is
    ready is always the author's. A typed name travels on its own path and can reach the
    server after a key pressed at once (CI lost that race once at load 15, after a fixed
    0.3 s sleep); the origin tests type it and wait until the server has it."""
    page = chromium.new_page(viewport={"width": width, "height": height})
    page.goto(url if author is None else with_author(url, author))
    page.get_by_role("button", name="Next [N]").wait_for(timeout=60_000)
    page.get_by_text(" of ", exact=False).first.wait_for(timeout=30_000)
    close_webgl_notice(page)
    wait_ready(page)
    if author is not None:
        wait_author(page, author)
    return page


def with_author(url: str, author: str) -> str:
    """`url` with `?author=AUTHOR` (in place of any author it names)."""
    parts = urllib.parse.urlsplit(url)
    query = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
    query = [(key, value) for key, value in query if key != "author"] + [("author", author)]
    return urllib.parse.urlunsplit(parts._replace(query=urllib.parse.urlencode(query)))


def wait_author(page: Any, author: str, timeout_s: float = 20.0) -> None:
    """Wait until the page's Author field reads `author`."""
    field = input_in_row(page, "Author")
    deadline = time.monotonic() + timeout_s
    value = ""
    while time.monotonic() < deadline:
        with contextlib.suppress(Exception):
            value = str(field.input_value(timeout=1000))
            if value == author:
                return
        time.sleep(0.1)
    raise AssertionError(f"the Author field reads {value!r}, not {author!r}, after {timeout_s} s")


READY = "() => !!window.__tl && !!window.__tl.gen && window.__tl.drawn === window.__tl.gen"


def generation(page: Any) -> str:
    """What the page last heard from the server (a new value after each switch or key)."""
    return str(page.evaluate("() => window.__tl ? window.__tl.gen : ''"))


def wait_ready(page: Any, timeout_s: float = 20.0, after: str | None = None) -> None:
    """Wait until the page has drawn the segment it shows and told the server (keys act);
    with `after` (a `generation`), until it has heard something newer from the server."""
    newer = "" if after is None else f" && window.__tl.gen !== {json.dumps(after)}"
    page.wait_for_function(READY + " && !window.__tl.pending" + newer, timeout=timeout_s * 1000)


_STATUS_BEFORE: weakref.WeakKeyDictionary[Any, tuple[str, str]] = weakref.WeakKeyDictionary()


def press(page: Any, key: str) -> None:
    """Press `key` once the page is ready for it (as a labeller who looks before pressing).
    The status line is noted first, so that the next `wait_saved` waits for a new one."""
    wait_ready(page)
    with contextlib.suppress(Exception):  # no status line yet
        _STATUS_BEFORE[page] = (status_text(page), generation(page))
    page.keyboard.press(key)


def input_in_row(page: Any, label: str) -> Any:
    """The input in the row whose label reads `label` (viser lays out label | input)."""
    literal = label.replace("'", "\\'")
    return page.locator(
        f"xpath=//*[normalize-space(text())='{literal}']/ancestor::*[.//input][1]//input"
    ).first


def choose(page: Any, label: str, option: str) -> None:
    """Pick `option` in the dropdown of row `label`, then leave the input (for hotkeys)."""
    input_in_row(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()
    blur(page)


def blur(page: Any) -> None:
    page.evaluate("() => document.activeElement && document.activeElement.blur()")


def status_text(page: Any) -> str:
    return str(page.locator("text=/Saved|Not saved|Not done|Saving|Nothing/").last.inner_text())


def _answered(page: Any, before_gen: str) -> bool:
    """The page has drawn a generation newer than `before_gen` (the server answered)."""
    return bool(
        page.evaluate(
            "(g) => !!window.__tl && window.__tl.gen !== g"
            " && window.__tl.drawn === window.__tl.gen",
            before_gen,
        )
    )


def wait_saved(page: Any, contains: str = "", timeout_s: float = 20.0) -> str:
    """Wait until the status line says saved (and contains `contains`); its text. After a
    `press`, only a status line the server wrote after the key counts: one whose text differs
    from the one before the key, or, since two saves of one label in one second read the
    same, one that came with the server's answer to the key (a newer generation, drawn)."""
    before_text, before_gen = _STATUS_BEFORE.pop(page, (None, None))
    deadline = time.monotonic() + timeout_s
    text = ""
    while time.monotonic() < deadline:
        with contextlib.suppress(Exception):
            text = status_text(page)
            new = text != before_text or (before_gen is not None and _answered(page, before_gen))
            if text.startswith("Saved") and contains in text and new:
                return text
            if "Not saved" in text or "Not done" in text:
                raise AssertionError(text)
        time.sleep(0.1)
    raise AssertionError(f"not saved within {timeout_s} s; status: {text!r}")


def screenshot(page: Any, name: str) -> Path:
    """Save the page as web/artifacts/NAME.png (or under $TERRAINLOG_WEB_ARTIFACTS)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path
