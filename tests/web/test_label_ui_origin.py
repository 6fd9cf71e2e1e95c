"""The labelling UI against a hostile web page, in a real browser (Debian's chromium).

The hostile page is viser's own client, served from http://attacker.example:PORT (the
browser resolves that name to this machine) and pointed at the labelling server with
`?websocket=ws://127.0.0.1:…`: if its WebSocket were accepted it would show the whole
labelling panel and label with a key press, as the first test shows for an origin the
server was told to allow. Every other test checks that the page gets nothing and that no
label event lands, even with the real UI open in the same browser.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
import viser
from access_support import human_events, make_store, serve_app, wait_for_event
from harness import CHROMIUM_FLAGS, blur, chromium_path, input_in_row, open_ui, wait_saved
from ui_support import wait_for

from terrainlog.label_ui.app import LabelApp

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        chromium_path() is None, reason="needs chromium (apt-get install -y chromium)"
    ),
]

ATTACKER = "attacker.example"
VISER_PAGE = Path(viser.__file__).parent / "client" / "build" / "index.html"
NEXT = "Next [N]"
OPEN_SOCKET = """([url, protocol]) => new Promise((resolve) => {
    const socket = new WebSocket(url, [protocol]);
    socket.onopen = () => { socket.close(); resolve("open"); };
    socket.onerror = () => resolve("error");
    setTimeout(() => resolve("timeout"), 30000);
})"""


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_store(tmp_path_factory.mktemp("origin-sim"))


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Path:
    import shutil

    copy = tmp_path / "store"
    shutil.copytree(base_store, copy)
    return copy


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """Headless chromium in which attacker.example is this machine."""
    from playwright.sync_api import sync_playwright

    flags = [*CHROMIUM_FLAGS, f"--host-resolver-rules=MAP {ATTACKER} 127.0.0.1"]
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium_path(), args=flags)
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def hostile_site() -> Iterator[str]:
    """http://attacker.example:PORT/ serving viser's client page; its origin."""
    page = VISER_PAGE.read_bytes()

    class Hostile(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(page)))
            self.end_headers()
            self.wfile.write(page)

        def log_message(self, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Hostile)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://{ATTACKER}:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def ws_of(app: LabelApp) -> str:
    return f"ws://127.0.0.1:{app.server.get_port()}"


def open_hostile(browser_or_context: Any, origin: str, app: LabelApp) -> Any:
    page = browser_or_context.new_page()
    page.goto(f"{origin}/?websocket={ws_of(app)}")
    return page


def refused_origin(app: LabelApp, origin: str, timeout_s: float = 20.0) -> None:
    """Wait until the guard has refused a request from `origin`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(f"Origin {origin} " in r.reason for r in list(app.guard.refusals)):
            return
        time.sleep(0.1)
    raise AssertionError(f"no refusal of {origin}: {list(app.guard.refusals)}")


def type_author(page: Any, author: str, app: LabelApp) -> None:
    """Type `author` into the page and wait until the server has it (a key pressed before
    the name arrives is refused, as a labeller who presses too soon is told)."""

    def known() -> bool:
        return bool(app.clients()) and app.clients()[-1].author_name() == author  # newest page

    for _attempt in range(3):  # a name typed while a reloaded page still wires up can be lost
        input_in_row(page, "Author").fill(author)
        blur(page)
        try:
            wait_for(known, timeout_s=10.0, what=f"the server knowing author {author!r}")
            return
        except AssertionError:
            input_in_row(page, "Author").fill("")  # typed again, as a labeller would
    wait_for(known, timeout_s=1.0, what=f"the server knowing author {author!r}")


def test_the_hostile_page_labels_when_its_origin_is_allowed(store: Path) -> None:
    """The weapon works: told to allow attacker.example, the server lets it label."""
    with hostile_site() as origin, chromium() as browser:
        allowed = origin.removeprefix("http://")
        with serve_app(store, token=False, allow_hosts=[allowed]) as app:
            page = open_hostile(browser, origin, app)
            page.get_by_role("button", name=NEXT).wait_for(timeout=60_000)
            type_author(page, "mallory", app)
            page.keyboard.press("1")
            assert wait_for_event(store, "mallory")["label"] == "asphalt"


@pytest.mark.parametrize("token", [True, False], ids=["token", "no-token"])
def test_a_hostile_page_in_the_labellers_browser_is_refused(store: Path, token: bool) -> None:
    with hostile_site() as origin, chromium() as browser, serve_app(store, token=token) as app:
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        own = context.new_page()  # the labeller's own tab, token cookie set
        own.goto(app.url)
        own.get_by_role("button", name=NEXT).wait_for(timeout=60_000)
        type_author(own, "ann", app)
        own.keyboard.press("1")
        wait_saved(own, "asphalt")
        protocol = f"viser-v{viser.__version__}"
        assert own.evaluate(OPEN_SOCKET, [ws_of(app), protocol]) == "open"

        hostile = open_hostile(context, origin, app)
        refused_origin(app, origin)
        assert hostile.evaluate(OPEN_SOCKET, [ws_of(app), protocol]) == "error"
        hostile.keyboard.press("1")
        hostile.keyboard.press("3")
        time.sleep(1.0)
        assert hostile.get_by_role("button", name=NEXT).count() == 0
    assert [(e["author"], e["label"]) for e in human_events(store)] == [("ann", "asphalt")]


def test_the_token_url_labels_and_a_reload_without_it_keeps_working(store: Path) -> None:
    with chromium() as browser, serve_app(store) as app:
        page = open_ui(browser, app.url, author="ann")
        page.keyboard.press("1")
        wait_saved(page, "asphalt")
        page.goto(app.base_url)  # the cookie the token set carries the reload
        page.get_by_role("button", name=NEXT).wait_for(timeout=60_000)
        type_author(page, "ann", app)
        page.keyboard.press("3")
        wait_saved(page, "ice")
    labels = sorted((e["author"], e["label"]) for e in human_events(store))
    assert labels == [("ann", "asphalt"), ("ann", "ice")]


def test_without_the_token_the_page_is_refused(store: Path) -> None:
    with chromium() as browser, serve_app(store) as app:
        port, token = app.server.get_port(), app.guard.token
        page = browser.new_page()
        for url, why in [
            (app.base_url, "asks for its token"),
            (f"{app.base_url}?token=not-the-token", "wrong token"),
            (f"http://{ATTACKER}:{port}/?token={token}", "not one of this server's names"),
        ]:
            response = page.goto(url)
            assert response is not None and response.status == 403, url
            assert why in page.inner_text("body")
            assert page.get_by_role("button", name=NEXT).count() == 0
    assert human_events(store) == []
