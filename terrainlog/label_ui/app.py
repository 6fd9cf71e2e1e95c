"""The labelling UI: a viser server whose panels review segments and append label events.

One `LabelApp` serves every browser that connects; each browser (`ClientView`) has its own
author, queue order and filters, current segment and undo history. Label actions go
through the shared `LabelSession`, which commits to the store before the status line says
"saved". A poller re-reads the labels table a few times a second and redraws what changed,
so every browser sees the others' labels within a second; it also takes the segments of
logs ingested meanwhile into the queue (each page's filters and order follow).

Besides keys and buttons, a page moves by clicking: a segment's marker on the path, a place
on the whole-log strip (the segment there opens; the shown segment's mark is never narrower
than `MIN_MARK_FRACTION` of the strip, so a 0.6 s contact in a 3 min log stays visible),
or a hit of the queue search (segment id prefix, label or log). A model's suggestion is
drawn as colour: a band in every plot, in the suggested terrain's colour, as high as the
model's confidence, and pale markers on the path for segments nobody labelled yet.

Where the code is: this module holds the server (`LabelApp`: the poller, the claims'
renewer, the `Notifier`); `view.py` holds one browser's page (`ClientView`), the one place
that decides what a change redraws (`show`, `saved`, `notified`) and the page's key sync;
`panels/` holds the page's parts, each owning its GUI handles and its state: `queue.py`
(order, filters, search, progress), `segment.py` (the segment's text, next and previous,
its claim), `signals.py` (whole-log strip and plots), `path.py` (3D path and markers),
`labelling.py` (terrain keys, undo, label options, contact review and boundaries), `spans.py`
(a span dragged on the strip or a plot, labelled with one key, undone as one) and `review.py`
(reviewer mode: disagreements, settling, agreement and kappa per pair of authors).

The deadlock rule: a thread that holds one view's lock never takes another view's lock,
and never calls another view's method. A view that saved a label tells the others through
`LabelApp.labels_changed`, which only posts a note to the `Notifier` and returns at once;
the notifier's own thread delivers it, holding one view's lock at a time and nothing else.
Panels are called only by their own view, with its lock held (the lock is re-entrant).
"""

from __future__ import annotations

import contextlib
import secrets
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import viser

from terrainlog.label_ui.attach import start_guarded
from terrainlog.label_ui.claims import ClaimBook
from terrainlog.label_ui.guard import Guard, new_token
from terrainlog.label_ui.looks import PALETTE, UNLABELLED, suggestion_colour, terrain_colours
from terrainlog.label_ui.panels.path import SUGGESTED_SCALE
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.session import LabelSession
from terrainlog.label_ui.view import ClientView
from terrainlog.label_ui.views import LogViews
from terrainlog.label_ui.watch import ACTIVITY, exit_by, watchdog_from_env
from terrainlog.store.maintenance import Maintainer

__all__ = [
    "PALETTE",
    "POLL_S",
    "STOP_S",
    "SUGGESTED_SCALE",
    "UNLABELLED",
    "ClientView",
    "LabelApp",
    "Notifier",
    "stop_then_exit",
    "suggestion_colour",
    "terrain_colours",
    "wait_for_clients",
]

POLL_S = 0.25  # how often the labels table is re-read for other writers' events
RENEW_S = 5.0  # how often this server renews its pages' claims (a lease is claims.LEASE_S)
STOP_S = 1.0  # `LabelApp.stop` waits at most this long for its threads
EXIT_S = 1.2  # `terrainlog label` has ended this long after SIGTERM, whatever its threads do
DELIVER_WAIT_S = 0.2  # the notifier waits this long for a busy view's lock, then goes on


class Notifier:
    """The one way a server's views hear of a change: labels saved (by a page of this
    server or by another writer), the taxonomy grown, a claim lost.

    The rule (docs/architecture.md, "The labelling UI"): a thread that holds a view's lock
    never takes another view's lock. `post` only notes which views must redraw and
    returns at once, whatever locks its caller holds; one thread per server delivers, taking
    the lock of one view at a time and holding nothing else, so two pages labelling at the
    same moment never wait for each other. A view whose lock stays busy for
    `DELIVER_WAIT_S` is passed over and tried again, so one slow page never holds up the
    others; notes for one view coalesce (ten labels, one redraw).
    """

    RETRY_S = 0.05

    def __init__(self, views: Callable[[], list[ClientView]]) -> None:
        self._views = views
        self._cond = threading.Condition()
        self._due: dict[ClientView, set[str]] = {}
        self._stopped = False
        self.delivered = 0  # deliveries so far (a view and what changed)
        self._thread = threading.Thread(target=self._run, name="label-notify", daemon=True)
        self._thread.start()

    def post(self, what: str, to: Sequence[ClientView] | None = None, skip: object = None) -> None:
        """Tell `to` (default: every view but `skip`) that `what` changed ("labels",
        "terrains", "claim"); delivered later by the notifier's thread."""
        views = self._views() if to is None else list(to)
        with self._cond:
            for view in views:
                if view is not skip:
                    self._due.setdefault(view, set()).add(what)
            self._cond.notify()

    def stop(self, timeout_s: float = 1.0) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify()
        self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._due and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                due, self._due = self._due, {}
            live = set(self._views())
            left: dict[ClientView, set[str]] = {}
            for view, kinds in due.items():
                if view not in live:
                    continue  # the browser left
                if not view.lock.acquire(timeout=DELIVER_WAIT_S):
                    left[view] = kinds  # busy (a switch, a commit): later
                    continue
                try:
                    with ACTIVITY.busy(f"telling {view.lock.name} of {sorted(kinds)}"):
                        for kind in sorted(kinds):
                            with contextlib.suppress(Exception):  # a browser that just left
                                view.notified(kind)
                            self.delivered += 1
                finally:
                    view.lock.release()
            if left:
                with self._cond:
                    for view, kinds in left.items():
                        self._due.setdefault(view, set()).update(kinds)
                    self._cond.wait(self.RETRY_S)


class LabelApp:
    """The server: the store's queue, the session, and one `ClientView` per browser.

    A `Guard` checks every request before viser sees it: Host and Origin must name this
    server (or one of `allow_hosts`), and unless `token` is False the request must carry
    the token generated here, which `url` shows.
    """

    def __init__(
        self,
        session: LabelSession,
        views: LogViews,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        author: str = "",
        context_fraction: float = 0.25,
        token: bool | str = True,
        allow_hosts: Sequence[str] = (),
    ) -> None:
        chosen = token if isinstance(token, str) else new_token() if token else None
        self.guard = Guard(host, token=chosen, allow_hosts=allow_hosts)
        self.session = session
        self.views = views
        self.author = author
        self.context_fraction = context_fraction
        self.terrains = list(session.taxonomy.terrains)
        self.colours = terrain_colours(self.terrains)
        self.server = start_guarded(self.guard, host=host, port=port)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.claims = ClaimBook(session.store.root)
        self.server_id = secrets.token_hex(4)  # claims name their server and page
        self._clients: dict[int, ClientView] = {}
        self._lock = threading.Lock()  # the dict of views only: held for no call
        self._stop = threading.Event()
        self.notifier = Notifier(self.clients)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._poller = threading.Thread(target=self._poll, name="label-poll", daemon=True)
        self._poller.start()
        self._renewer = threading.Thread(target=self._renew, name="label-claims", daemon=True)
        self._renewer.start()
        self.background = ThreadPoolExecutor(max_workers=2, thread_name_prefix="label-bg")
        # The labels table's compaction, due every few hundred labels, runs in a thread of
        # its own: no key waits for it (on S3 under load it took over 10 s).
        self.maintainer = Maintainer()
        session.maintain = self.maintainer
        self.watchdog = watchdog_from_env()  # $TERRAINLOG_LABEL_WATCHDOG_S: stuck threads
        self.prewarmed = self.views.prewarm(self.queue.log_ids())
        # Every segment's row object, made while the first page loads (the queue's orders,
        # filters and first segment need only its table): nothing waits for them before
        # the first draw.
        self.rows_made = threading.Thread(target=self._make_rows, name="label-rows", daemon=True)
        self.rows_made.start()

    @property
    def queue(self) -> SegmentQueue:
        return self.session.queue

    @property
    def base_url(self) -> str:
        """The page's address without the token."""
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
        shown = f"[{shown}]" if ":" in shown else shown
        return f"http://{shown}:{self.server.get_port()}/"

    @property
    def url(self) -> str:
        """The address to open: with `?token=…` unless the app runs without a token."""
        token = self.guard.token
        return self.base_url if token is None else f"{self.base_url}?token={token}"

    def stop(self, within_s: float = STOP_S) -> None:
        """Stop polling, notifying and serving; release the pages' claims. Waits for its
        own threads at most `within_s` in all (a thread stuck elsewhere is left behind:
        `terrainlog label` then ends the process, see `watch.exit_by`)."""
        deadline = time.monotonic() + within_s
        self._stop.set()
        self.notifier.stop(timeout_s=within_s / 3)
        for thread in (self._poller, self._renewer):
            thread.join(timeout=max(deadline - time.monotonic(), 0.0))
        for view in self.clients():
            view.release_claim()
        self.background.shutdown(wait=False, cancel_futures=True)
        self.maintainer.stop(timeout_s=0.0)  # a run in progress is journalled: never waited for
        self.server.stop()
        self.views.close()

    def clients(self) -> list[ClientView]:
        with self._lock:
            return list(self._clients.values())

    def _connect(self, client: viser.ClientHandle) -> None:
        view = ClientView(self, client)
        with self._lock:
            self._clients[client.client_id] = view
        view.build()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._clients.pop(client.client_id, None)
        if view is not None:
            view.release_claim()

    def _make_rows(self) -> None:
        with contextlib.suppress(Exception), ACTIVITY.busy("making the queue's rows"):
            self.queue.make_rows()

    def _poll(self) -> None:
        """Every `POLL_S`: the label events other writers appended, and the segments of
        logs ingested since (a look at two tables' versions when none was)."""
        while not self._stop.wait(POLL_S):
            try:  # apart from the labels: a fault here never stops their poll
                with ACTIVITY.busy("reading the segments and logs tables for new logs"):
                    grown = self.queue.refresh_segments(self.session.store)
                if grown:
                    self.notifier.post("segments")
            except Exception:  # a table mid-commit; the next poll reads it
                pass
            try:
                with ACTIVITY.busy("reading the labels table for other writers' events"):
                    changed = self.session.refresh()
            except Exception:  # a table mid-commit; the next poll reads it
                continue
            if changed:
                self.labels_changed()

    def _renew(self) -> None:
        """Renew the pages' claims every `RENEW_S` (a thread of its own, so that a slow
        read of the labels table never lets a claim lapse); a page whose claim another
        page took meanwhile (this server was stalled past the lease) is told so."""
        while not self._stop.wait(RENEW_S):
            views = [v for v in self.clients() if v.current]
            with contextlib.suppress(OSError), ACTIVITY.busy("renewing claims"):
                lost = self.claims.renew(v.claim_key() for v in views)
                if lost:
                    taken = [v for v in views if v.current in lost and v.claimed == v.current]
                    self.notifier.post("claim", to=taken)
                self.claims.sweep()  # lapsed claims: every switch lists the folder

    def add_terrain(self, name: str) -> bool:
        """Make `name` a terrain of the store's taxonomy (unclassified) unless it is one;
        True when it was added. Every page's terrain list follows."""
        added = self.session.add_terrain(name)
        if name not in self.terrains:
            self.terrains.append(name)
            self.colours = terrain_colours(self.terrains)
            self.notifier.post("terrains")
        return added

    def labels_changed(self, skip: ClientView | None = None) -> None:
        """Every view (but `skip`, which redrew itself) redraws what labels show; returns
        at once (`Notifier`): never call a view's method for another view."""
        self.notifier.post("labels", skip=skip)


def stop_then_exit(app: LabelApp, within_s: float = EXIT_S) -> None:
    """What `terrainlog label` does on SIGTERM or Ctrl+C: `app.stop`, with the process
    ended `within_s` from now whatever its threads do (`watch.exit_by`): a viser callback
    stuck on a lock or a hung file system would otherwise keep the interpreter from exiting.
    Every label the page called saved was committed before it said so; a commit still in
    flight is left to the store's journal, as after a kill."""
    exit_by(within_s)
    app.stop(within_s=min(STOP_S, within_s * 0.7))


def wait_for_clients(app: LabelApp, count: int, timeout_s: float = 30.0) -> list[ClientView]:
    """The first `count` browsers to connect (tests and demos)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        views = app.clients()
        if len(views) >= count and all(v.current is not None for v in views):
            return views
        time.sleep(0.05)
    raise TimeoutError(f"{count} browsers did not connect within {timeout_s} s")
