"""The labelling UI: a viser server whose panels review segments and append label events.

One `LabelApp` serves every browser that connects; each browser (`ClientView`) has its own
author, queue order and filters, current segment and undo history. Label actions go
through the shared `LabelSession`, which commits to the store before the status line says
"saved". A poller re-reads the labels table a few times a second and redraws what changed,
so every browser sees the others' labels within a second.

Besides keys and buttons, a page moves by clicking: a segment's marker on the path, a place
on the whole-log strip (the segment there opens; the shown segment's mark is never narrower
than `MIN_MARK_FRACTION` of the strip, so a 0.6 s contact in a 3 min log stays visible),
or a hit of the queue search (segment id prefix, label or log). A model's suggestion is
drawn as colour: a band in every plot, in the suggested terrain's colour, as high as the
model's confidence, and pale markers on the path for segments nobody labelled yet.
"""

from __future__ import annotations

import contextlib
import html
import math
import secrets
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from terrainlog.errors import TerrainlogError
from terrainlog.label_ui.attach import start_guarded
from terrainlog.label_ui.claims import ClaimBook
from terrainlog.label_ui.guard import Guard, new_token
from terrainlog.label_ui.page import (
    CURSOR_SYNC,
    PICK_LABEL,
    SYNC_LABEL,
    parse_ack,
    parse_pick,
    script_html,
    sync_html,
)
from terrainlog.label_ui.queue import ORDERS, STATES, QueueFilter, SegmentQueue, SegmentRow
from terrainlog.label_ui.session import Action, LabelSession
from terrainlog.label_ui.signals import SIGNAL_PALETTE, PlotGroup, plot_groups
from terrainlog.label_ui.views import LogViews, SegmentWindow, strip_span
from terrainlog.label_ui.watch import ACTIVITY, ViewLock, exit_by, watchdog_from_env

__all__ = [
    "POLL_S",
    "STOP_S",
    "ClientView",
    "LabelApp",
    "Notifier",
    "stop_then_exit",
    "suggestion_colour",
    "terrain_colours",
]

POLL_S = 0.25  # how often the labels table is re-read for other writers' events
RENEW_S = 5.0  # how often this server renews its pages' claims (a lease is claims.LEASE_S)
STOP_S = 1.0  # `LabelApp.stop` waits at most this long for its threads
EXIT_S = 1.2  # `terrainlog label` has ended this long after SIGTERM, whatever its threads do
DELIVER_WAIT_S = 0.2  # the notifier waits this long for a busy view's lock, then goes on
DEFAULT_CHANNELS = 2  # channels plotted when a log opens
CONTROLS_PX = 400  # the control panel, docked left
SIGNALS_PX = 1000  # the plots panel, docked right: 62% of a 1600 px wide window
PLOT_HEIGHT = 165  # px: five plots and the whole-log strip fit a 1000 px high window
MAX_MARKERS = 120  # clickable markers around the current segment
PATH_SEGMENTS = 250  # the path is drawn as this many segments at most: a software-rendered
# frame of a 2000-segment path took 60 to 80 ms, blocking the page (1 frame a second at rest)
MARKER_SUBDIVISIONS = 1  # 80 faces a marker (viser's default, 3, is 1280): a light 3D view
SCENE_PAUSE_S = 0.3  # the 3D view follows a segment the page has stayed on this long
# A key that reaches the server before the page's acknowledgement of the plots (the two
# travel on their own paths) waits this long for it; a key still waiting then is refused.
KEY_WAIT_S = 1.0
CAMERA_KEEP_M = 0.8  # the camera moves only when the segment is farther than this
UNLABELLED = (150, 150, 150)
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (90, 90, 200),
)
HOTKEYS = tuple("123456789")
COMMAND_KEYS = "npuarzxcvs"  # next, previous, undo, accept, reject, four nudges, save
NUDGE_S = 0.01  # one boundary key moves an edge this far (at least one sample)
BRUSH_LABEL = "tlbrush"  # the hidden input a drag on a plot reports its region through
MIN_MARK_FRACTION = 0.008  # the shown segment's mark on the whole-log strip: at least this
SEARCH_HITS = 12  # queue search hits listed
SUGGESTED_SCALE = 0.7  # markers of segments only the model labelled are this much smaller
COLOUR_LEGEND = (
    "**Path and markers**: a terrain's colour is a label; pale and small, the model's "
    "suggestion (paler: less confident); grey: unlabelled; the large marker is the segment "
    "shown.  \n**Plots**: the grey shading between dark edges is the segment; the coloured "
    "strip along its top is the model's suggestion, as tall as its confidence."
)


def terrain_colours(terrains: list[str]) -> dict[str, tuple[int, int, int]]:
    return {t: PALETTE[i % len(PALETTE)] for i, t in enumerate(terrains)}


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def suggestion_colour(rgb: tuple[int, int, int], confidence: float) -> tuple[int, int, int]:
    """A terrain colour paled towards white the less confident the model is (an unknown
    confidence counts as 0.5): the look of a segment only a model labelled."""
    sure = 0.5 if not math.isfinite(confidence) else min(max(confidence, 0.0), 1.0)
    share = 0.25 + 0.6 * sure
    return tuple(round(255 * (1 - share) + c * share) for c in rgb)  # type: ignore[return-value]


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
        self.watchdog = watchdog_from_env()  # $TERRAINLOG_LABEL_WATCHDOG_S: stuck threads
        self.prewarmed = self.views.prewarm(list(dict.fromkeys(r.log_id for r in self.queue.rows)))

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

    def _poll(self) -> None:
        while not self._stop.wait(POLL_S):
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


@dataclass
class _Plot:
    fields: tuple[str, ...]
    handle: Any


class ClientView:
    """One browser's panels and state."""

    def __init__(self, app: LabelApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        self.current: str | None = None
        self.order_ids: list[str] = []
        self.history: list[Action] = []  # this browser's actions, for undo
        self.shown_channels: dict[str, bool] = {}
        self.marker_log: str | None = None
        self.lock = ViewLock(f"view {client.client_id}'s lock")
        self._plots: dict[str, _Plot] = {}
        self._markers: dict[str, Any] = {}
        self._channel_boxes: dict[str, Any] = {}
        self._overview_plot: Any = None  # the whole-log strip, made with the panels
        self._strip_key: tuple[str, str] | None = None  # the log and channel it shows
        self._band_colour = ""  # the model band's colour in the plots ("" : no suggestion)
        self._band_confidence = 0.0  # the model band's height: the suggestion's confidence
        self._span: tuple[float, float] | None = None  # the plots' shading (plot seconds)
        self._marker_looks: dict[str, tuple[tuple[int, int, int], float]] = {}
        self._path_key: tuple[str, bytes] | None = None
        self._path_state: tuple[str, int | None, int] | None = None  # what coloured the path
        self._scene_pending: SegmentRow | None = None  # the path's update, after the plots
        self._shows = 0  # segments shown so far (the 3D view follows the latest, after a pause)
        self._nonce = secrets.token_hex(3)  # generations of this view, not of an earlier one
        self._count = 0
        self.gen = ""  # what the page must draw before a key acts (`_publish`)
        self.acked = ""  # the last generation the page says it drew
        self.ignored_keys = 0
        self._waiting_key: tuple[Callable[[Any], None], Any, str] | None = None
        self._x0 = 0.0
        self._offset = 0.0  # plot time minus clock time (s)
        self._setting_bounds = False
        self._looking_at: tuple[float, float, str] | None = None
        self.opened_at = time.time()  # labels after this are skipped when moving on
        self.holder = f"{app.server_id}/{client.client_id}"
        self.claimed: str | None = None
        self._claim_labelled_at = 0.0  # the time of this page's label on `claimed` (0: none)
        self.held_by: str | None = None  # the author of another page that holds `current`

    # ---------------------------------------------------------------- building the panels
    def build(self) -> None:
        gui, app = self.client.gui, self.app
        queue = app.queue
        with self.lock:
            gui.main_panel.dock_left()
            gui.main_panel.set_width(CONTROLS_PX)
            self._build_signals_panel()
            with gui.add_folder("Labeller"):
                self.author = gui.add_text("Author", initial_value=app.author)
                self.progress = gui.add_markdown("")
            with gui.add_folder("Segment"):
                gui.add_html(script_html())  # the page script, sent once
                self.sync = gui.add_html(self._sync_html())
                self.sync_input = gui.add_text(SYNC_LABEL, initial_value="")
                self.sync_input.on_update(lambda _: self._on_ack())
                self.info = gui.add_markdown("")
                prev_button = gui.add_button("Previous [P]")
                next_button = gui.add_button("Next [N]")
            with gui.add_folder("Label"):
                self.terrain_buttons = {}
                for terrain, key in zip(app.terrains, HOTKEYS, strict=False):
                    button = gui.add_button(f"{terrain} [{key}]", color=app.colours[terrain])
                    button.on_click(self._on_terrain(terrain))
                    self.terrain_buttons[terrain] = button
                    command = gui.add_command(f"Label {terrain}", hotkey=key)  # type: ignore[arg-type]
                    command.on_trigger(self._keyed(self._on_terrain(terrain)))
                if len(app.terrains) > len(HOTKEYS):
                    gui.add_markdown("More terrains: *Label options → Other terrain*")
                gui.add_button("Undo [U]").on_click(lambda _: self.undo())
                self.status = gui.add_markdown("Nothing saved yet in this browser.")
            self.contact_folder = gui.add_folder("Contact")
            with self.contact_folder:
                gui.add_button("Accept contact [A]").on_click(lambda _: self.review("accept"))
                gui.add_button("Reject contact [R]").on_click(lambda _: self.review("reject"))
                self.proposal_info = gui.add_markdown("")
            with gui.add_folder("Queue and filters"):
                self.order = gui.add_dropdown(
                    "Order", tuple(ORDERS), initial_value="unlabelled first"
                )
                self.log_filter = gui.add_dropdown(
                    "Log", ("all", *queue.log_names()), initial_value="all"
                )
                self.source_filter = gui.add_dropdown(
                    "Source label", ("all", *queue.source_labels()), initial_value="all"
                )
                self.state_filter = gui.add_dropdown("Show", STATES, initial_value="all")
                self.detector_filter = gui.add_dropdown(
                    "Detector", ("all", *queue.detectors()), initial_value="all"
                )
                self.goto = gui.add_text("Go to segment", initial_value="", hint="a segment id")
                self.goto.on_update(lambda _: self._go_to())
                self.search = gui.add_text(
                    "Search queue", initial_value="", hint="segment id prefix, label or log"
                )
                self.search.on_update(lambda _: self._search())
                self.search_hits = gui.add_html("")
                self.pick = gui.add_text(PICK_LABEL, initial_value="")
                self.pick.on_update(lambda _: self._picked())
            with gui.add_folder("Label options"):
                self.other = gui.add_dropdown(
                    "Other terrain", tuple(app.terrains), initial_value=app.terrains[0]
                )
                apply = gui.add_button(f"Apply {app.terrains[0]}")
                apply.on_click(lambda _: self.label(self.other.value))
                self.other.on_update(lambda _: setattr(apply, "label", f"Apply {self.other.value}"))
                self.new_terrain = gui.add_text(
                    "New terrain", initial_value="", hint="a terrain name, e.g. lava"
                )
                gui.add_button("Add terrain and label").on_click(lambda _: self.add_terrain())
                self.run_length = gui.add_number(
                    "Run length", initial_value=1, min=1, max=10_000, step=1
                )
                self.advance = gui.add_checkbox("Label and next", initial_value=True)
                self.attach = gui.add_checkbox("Attach attributes", initial_value=False)
                self.attribute_inputs = {
                    a.name: gui.add_number(
                        f"{a.name} [{a.unit}]",
                        initial_value=a.minimum,
                        min=a.minimum,
                        max=a.maximum,
                        step=(a.maximum - a.minimum) / 100 or 0.01,
                    )
                    for a in app.session.taxonomy.attributes.values()
                }
                self.note = gui.add_text("Note", initial_value="")
            with gui.add_folder("Hotkeys", expand_by_default=False):
                gui.add_markdown(self._hotkey_help())
            with gui.add_folder("Colours", expand_by_default=False):
                gui.add_markdown(COLOUR_LEGEND)
            self.channel_folder = gui.add_folder("Channels", expand_by_default=False)
            keyed = self._keyed
            gui.add_command("Next segment", hotkey="N").on_trigger(keyed(lambda _: self.step(1)))
            gui.add_command("Previous segment", hotkey="P").on_trigger(
                keyed(lambda _: self.step(-1))
            )
            gui.add_command("Undo last label", hotkey="U").on_trigger(keyed(lambda _: self.undo()))
            gui.add_command("Accept contact", hotkey="A").on_trigger(
                keyed(lambda _: self.review("accept"))
            )
            gui.add_command("Reject contact", hotkey="R").on_trigger(
                keyed(lambda _: self.review("reject"))
            )
            for key, edge, way in (("Z", 0, -1), ("X", 0, 1), ("C", 1, -1), ("V", 1, 1)):
                gui.add_command(f"Move edge {edge} by {way}", hotkey=key).on_trigger(  # type: ignore[arg-type]
                    keyed(self._on_nudge(edge, way))
                )
            gui.add_command("Save boundaries", hotkey="S").on_trigger(
                keyed(lambda _: self.save_bounds())
            )
            prev_button.on_click(lambda _: self.step(-1))
            next_button.on_click(lambda _: self.step(1))
            for handle in (
                self.order,
                self.log_filter,
                self.source_filter,
                self.state_filter,
                self.detector_filter,
            ):
                handle.on_update(lambda _: self.reorder())
            self.client.scene.set_up_direction("+z")
            # no shadow passes: a software-rendered frame of the path costs a tenth as much
            self.client.scene.configure_default_lights(cast_shadow=False)
            self.reorder()

    def _build_signals_panel(self) -> None:
        """The plots panel, docked right: most of the window; the 3D path is the smaller
        view left between it and the controls."""
        gui = self.client.gui
        self.signals_panel = gui.add_panel()
        with self.signals_panel.add_tab("Signals"):
            self.overview_folder = gui.add_folder("Whole log")
            with self.overview_folder:
                self.strip_info = gui.add_markdown("")
                self._overview_plot = gui.add_uplot(  # the page draws the segment's mark
                    (np.array([0.0, 1.0]), np.full(2, np.nan)),
                    ({"label": "s"}, {"label": "signal", "stroke": "#1f77b4", "width": 1}),
                    title="Whole log (click: open the segment there)",  # fixed: a new
                    scales={"x": {"time": False}},  # title would rebuild the chart
                    cursor={"drag": {"x": False, "y": False}},
                    height=120,
                )
            self.band_legend = gui.add_html("")
            self.plot_folder = gui.add_folder("Segment signals (drag across a plot: zoom all)")
            self.bounds_folder = gui.add_folder("Contact boundaries (drag across a plot: set)")
            with self.bounds_folder:
                self.bounds_info = gui.add_markdown("")
                self.bounds = gui.add_multi_slider(
                    "Boundaries (s)", min=0.0, max=1.0, step=0.001, initial_value=(0.25, 0.75)
                )
                self.bounds.on_update(lambda _: self._bounds_moved())
                for name, edge, way in (
                    ("Start earlier [Z]", 0, -1),
                    ("Start later [X]", 0, 1),
                    ("End earlier [C]", 1, -1),
                    ("End later [V]", 1, 1),
                ):
                    gui.add_button(name).on_click(self._on_nudge(edge, way))
                gui.add_button("Save boundaries [S]").on_click(lambda _: self.save_bounds())
                self.brush = gui.add_text(BRUSH_LABEL, initial_value="")
                self.brush.on_update(lambda _: self._brushed())
        self.signals_panel.dock_right()
        self.signals_panel.set_width(SIGNALS_PX)

    def _hotkey_help(self) -> str:
        terrains = ", ".join(
            f"{HOTKEYS[i]} {t}" for i, t in enumerate(self.app.terrains[: len(HOTKEYS)])
        )
        return (
            f"{terrains}  \nN next · P previous · U undo (again and again)  \n"
            "A accept the proposed label · R reject (contacts)  \n"
            "Z/X start earlier/later · C/V end earlier/later · S save boundaries  \n"
            "Keys act once the plots are drawn; a held key acts once. Ctrl+K: all commands."
        )

    def _on_terrain(self, terrain: str) -> Callable[[Any], None]:
        return lambda _event: self.label(terrain)

    # ---------------------------------------------------------------- keys and the page
    def keys_ready(self) -> bool:
        """True when the page said it drew what the server last published."""
        return self.acked == self.gen

    def _keyed(self, act: Callable[[Any], None]) -> Callable[[Any], None]:
        """`act` for a hotkey: done only when the page drew the segment it would act on;
        either way the page gets a new generation, its answer to the key. A key that comes
        before the page's acknowledgement of what the server published last waits for it
        (`KEY_WAIT_S`, one key at a time): the page lets a key through only once it has
        drawn, but its acknowledgement can arrive after the key."""

        def run(event: Any) -> None:
            with self.lock:
                if self.keys_ready():
                    act(event)
                elif self._waiting_key is None:
                    self._waiting_key = (act, event, self.gen)
                    timer = threading.Timer(KEY_WAIT_S, self._key_lapsed, args=(self.gen,))
                    timer.daemon = True
                    timer.start()
                    return  # answered once the acknowledgement comes, or refused
                else:
                    self.ignored_keys += 1
                self._publish()

        return run

    def _settle_waiting_key(self) -> None:
        """Act on the key waiting for this acknowledgement, or refuse it when the server
        has published something newer since it came (it was meant for what went)."""
        if self._waiting_key is None:
            return
        act, event, gen = self._waiting_key
        if gen != self.gen:
            self._waiting_key = None
            self.ignored_keys += 1
            self._publish()
        elif self.keys_ready():
            self._waiting_key = None
            act(event)
            self._publish()

    def _key_lapsed(self, gen: str) -> None:
        if self not in self.app.clients():
            return  # the browser left meanwhile
        with contextlib.suppress(Exception), self.lock:  # suppress: one leaving just now
            if self._waiting_key is not None and self._waiting_key[2] == gen:
                self._waiting_key = None
                self.ignored_keys += 1
                self._publish()

    def _sync_html(self) -> str:
        keys = "".join(HOTKEYS[: len(self.app.terrains)]) + COMMAND_KEYS
        plots = [p.handle._impl.uuid for p in self._plots.values()]
        brush = self.current is not None and self.app.queue.row(self.current).kind == "contact"
        return sync_html(
            self.gen,
            self._x0,
            plots,
            keys,
            self.current or "",
            refused=self.ignored_keys,
            brush=brush,
            strip=self._overview_plot._impl.uuid,
            mark=self._strip_mark(),
            suggest=self._band_colour,
            span=self._span,
            confidence=self._band_confidence,
        )

    def _strip_mark(self) -> tuple[float, float] | None:
        """The span the strip marks for the segment shown (seconds since the log's start)."""
        if self.current is None:
            return None
        row = self.app.queue.row(self.current)
        log = self.app.views.log(row.log_id)
        low, high = row.start_index / log.rate_hz, row.end_index / log.rate_hz
        return strip_span(low, high, MIN_MARK_FRACTION * log.sample_count / log.rate_hz)

    def _publish(self) -> None:
        """A new generation: keys wait until the page has drawn the plots sent before it."""
        self._count += 1
        self.gen = f"{self._nonce}-{self._count}"
        self.sync.content = self._sync_html()

    def _on_ack(self) -> None:
        gen, author, segment = parse_ack(self.sync_input.value)
        with self.lock:
            shown = self.author.value.strip()
            if author and author != shown:
                self.author.value = author  # type: ignore[misc]  # the page's name (its address) wins
                if shown:
                    self._say(f"Author {author}, from this page's address (the server's: {shown}).")
            if not self.acked and segment and segment != self.current and segment in self.app.queue:
                self.acked = gen
                self.show(segment)  # a reconnected page goes on where it was
                self._settle_waiting_key()
                return
            self.acked = gen
            row, self._scene_pending = self._scene_pending, None
            if row is not None and row.segment_id == self.current:
                # the plots are drawn: only now what the page does not wait for, so nothing
                # competes with the switch's answer for the interpreter or the page
                self._scene_after_pause(row)
                self.app.background.submit(self._update_overview, row)
                self.app.background.submit(self._read_ahead, row.segment_id)
            self._settle_waiting_key()

    def _scene_after_pause(self, row: SegmentRow) -> None:
        """Move the 3D view to `row` once the page has stayed on it `SCENE_PAUSE_S`: each
        change of the scene makes viser's page render it for a quarter of a second (in
        software WebGL, frames that hold up the page), so while a labeller flips through
        segments the path waits, and follows as soon as they stop on one."""
        shows = self._shows
        timer = threading.Timer(SCENE_PAUSE_S, self._scene_if_still, args=(row, shows))
        timer.daemon = True
        timer.start()

    def _scene_if_still(self, row: SegmentRow, shows: int) -> None:
        if self not in self.app.clients():
            return  # the browser left meanwhile
        with contextlib.suppress(Exception), self.lock:  # suppress: one leaving just now
            if self.current == row.segment_id and self._shows == shows:
                self._update_scene(row)

    # ---------------------------------------------------------------- queue and navigation
    def where(self) -> QueueFilter:
        return QueueFilter(
            order=self.order.value,
            log=self.log_filter.value,
            source_label=self.source_filter.value,
            state=self.state_filter.value,
            detector=self.detector_filter.value,
        )

    def reorder(self) -> None:
        with self.lock:
            self.order_ids = self.app.queue.ordered(self.where())
            self._move(-1, 1, stay=True)

    def step(self, delta: int) -> None:
        with self.lock:
            at = self.order_ids.index(self.current) if self.current in self.order_ids else -1
            self._move(at, delta)

    def _move(self, at: int, delta: int, stay: bool = False) -> None:
        """Show the first segment after position `at` (in direction `delta`) that no other
        page holds and nobody labelled since this page opened; the plain next one when
        every segment is held or done. `stay`: the segment shown now may be the one."""
        ids = self.order_ids
        if not ids:
            self.show(None)
            return
        others = self.app.claims.others(self.holder)
        count = len(ids)
        for k in range(1, count + 1):
            candidate = ids[(at + k * delta) % count]
            if candidate == self.current and count > 1 and not stay:
                continue
            held = others.get(candidate)
            if held is not None and not held.seen_by(self.app.queue.label_times.get(candidate)):
                continue  # another page's, or lingering for a label not read here yet
            if self._done_since_open(candidate):
                continue
            if self.show(candidate, claim_or_skip=True):
                return
        self.show(ids[(at + delta) % count])

    def _go_to(self) -> None:
        """Open the segment whose id was typed (or pasted) into "Go to segment"."""
        self.open_segment(self.goto.value.strip())

    def open_segment(self, segment_id: str) -> None:
        """Show `segment_id` (a search hit, a strip click, a typed id), kept in this view's
        order so N and P go on from it."""
        with self.lock:
            if segment_id in self.app.queue and segment_id != self.current:
                if segment_id not in self.order_ids:
                    self.order_ids.append(segment_id)
                self.show(segment_id)

    def _search(self) -> None:
        """List the queue's segments matching the search (this view's order first)."""
        query = self.search.value.strip()
        with self.lock:
            hits = self.app.queue.search(query, first=self.order_ids) if query else []
            self.search_hits.content = self._hits_html(query, hits)

    def _hits_html(self, query: str, hits: list[str]) -> str:
        if not query:
            return ""
        if not hits:
            return f"<div>no segment matches <b>{html.escape(query)}</b></div>"
        queue = self.app.queue
        lines = []
        for segment_id in hits[:SEARCH_HITS]:
            row = queue.row(segment_id)
            label = queue.labels.get(segment_id) or "unlabelled"
            lines.append(
                f'<div data-tl-segment="{segment_id}" class="tl-hit" style="cursor:pointer;'
                'padding:1px 0;border-bottom:1px solid #eee">'
                f"<code>{segment_id}</code> · {html.escape(row.log_name)} · "
                f"{html.escape(row.kind)} {html.escape(row.member)} · {html.escape(label)}</div>"
            )
        more = len(hits) - SEARCH_HITS
        tail = f"<div>… and {more} more: type more of the id</div>" if more > 0 else ""
        count = f"<div>{len(hits)} match{'es' if len(hits) > 1 else ''} (click to open)</div>"
        return f'<div style="font-size:0.85em">{count}{"".join(lines)}{tail}</div>'

    def _picked(self) -> None:
        """A search hit clicked, or a place on the whole-log strip."""
        what, fields = parse_pick(self.pick.value)
        if what == "segment":
            self.open_segment(fields[0])
            return
        if what != "strip":
            return
        try:
            at_s, tolerance_s = float(fields[0]), abs(float(fields[1]))
        except ValueError:
            return
        with self.lock:
            target = self._segment_at(at_s, tolerance_s)
            if target is not None:
                self.open_segment(target)

    def _segment_at(self, at_s: float, tolerance_s: float) -> str | None:
        """The segment of the shown log at `at_s` s (or within `tolerance_s` of it): this
        view's segments before others, the shown leg and detector before others, then the
        nearest."""
        if self.current is None:
            return None
        shown = self.app.queue.row(self.current)
        rate = self.app.views.log(shown.log_id).rate_hz
        in_view = set(self.order_ids)

        def rank(r: SegmentRow) -> tuple[float, ...]:
            lo, hi = r.start_index / rate, r.end_index / rate
            gap = max(lo - at_s, at_s - hi, 0.0)
            other = (r.member, r.detector) != (shown.member, shown.detector)
            return (gap > tolerance_s, r.segment_id not in in_view, other, gap)

        near = [r for r in self.app.queue.of_log(shown.log_id) if rank(r)[0] is False]
        return min(near, key=rank).segment_id if near else None

    def _done_since_open(self, segment_id: str) -> bool:
        """Labelled by anyone after this page opened, or cleared by a person (a rejected or
        replaced contact), in a view of the work left."""
        if self.order.value == "disagreements" or self.state_filter.value == "labelled":
            return False
        queue = self.app.queue
        return (
            queue.label_times.get(segment_id, 0.0) > self.opened_at or segment_id in queue.cleared
        )

    def claim_key(self) -> tuple[str, str, str]:
        return (self.current or "", self.holder, self.author.value.strip())

    def release_claim(self) -> None:
        if self.claimed is not None:
            with contextlib.suppress(OSError):
                self.app.claims.release(
                    self.claimed, self.holder, labelled_at=self._claim_labelled_at
                )
            self.claimed, self._claim_labelled_at = None, 0.0

    def _claim(self, segment_id: str) -> bool:
        """Claim `segment_id` for this page; False (and `held_by` set) when another holds it."""
        if self.claimed != segment_id:
            self.release_claim()
        taken = self.app.claims.take(
            segment_id,
            self.holder,
            self.author.value.strip(),
            label_time=self.app.queue.label_times.get(segment_id),
        )
        if taken is None:
            other = self.app.claims.holder_of(segment_id)
            self.held_by = (other.author or "another page") if other else "another page"
            return False
        self.claimed, self.held_by = segment_id, None
        return True

    def show(self, segment_id: str | None, claim_or_skip: bool = False) -> bool:
        """Open `segment_id`: its plots, its place on the path, its label. With
        `claim_or_skip`, only if this page can claim it; True when it was opened."""
        with self.lock:
            if segment_id is not None:
                claimed = self._claim(segment_id)
                if claim_or_skip and not claimed:
                    return False
            else:
                self.release_claim()
            self.current = segment_id
            self._shows += 1
            if segment_id is None:
                self.info.content = "**No segment matches the filters.**"
                self._update_progress()
                self._publish()
                return True
            row = self.app.queue.row(segment_id)
            with self.client.atomic():  # one batch, applied by the page at once
                self._update_plots(row)
                self._update_bounds(row)
                self._scene_pending = row  # the path, strip and read-ahead: once drawn
                self._update_progress()
                self._publish()
                self._update_info(row)  # last: the text never runs ahead of the plots
            self.client.flush()  # sent now, not at the end of viser's message window
            return True

    # ---------------------------------------------------------------- labelling
    def add_terrain(self) -> None:
        """Label the segment with the terrain typed into "New terrain", adding it to the
        store's taxonomy first when it is new; a name the taxonomy cannot take is refused
        with the taxonomy's own message."""
        name = self.new_terrain.value.strip()
        with self.lock:
            if not name:
                self._say("Not saved: type a terrain name into New terrain first.", error=True)
                return
            if self._author() is None or self.current is None:
                return
            try:
                added = self.app.add_terrain(name)
            except TerrainlogError as exc:
                self._say(f"Not saved: {exc}", error=True)
                return
            self.label(name)
            if added and self.status.content.startswith("Saved"):
                self._say(
                    f"{self.status.content} · {name} added to the taxonomy as unclassified "
                    f"(`terrainlog labels taxonomy add {name} --class CLASS` gives it a class)"
                )

    def terrains_changed(self) -> None:
        """The taxonomy grew: the Other terrain dropdown lists every terrain."""
        with self.lock:
            self.other.options = tuple(self.app.terrains)

    def _author(self) -> str | None:
        name = self.author.value.strip()
        if not name:
            self._say("Not saved: type your name in Author first.", error=True)
            return None
        return name

    def label(self, terrain: str) -> None:
        with self.lock:
            author = self._author()
            if author is None or self.current is None:
                return
            run = self.app.queue.following(self.current, int(self.run_length.value))
            attributes = (
                {k: float(h.value) for k, h in self.attribute_inputs.items()}
                if self.attach.value
                else None
            )
            saved = self._act(
                lambda: self.app.session.label(
                    run, terrain, author, attributes=attributes, note=self.note.value.strip()
                )
            )
            if saved and self.advance.value:  # a refused label stays on its segment
                self._advance_past(run[-1])

    def undo(self) -> None:
        with self.lock:
            author = self._author()
            if author is None:
                return
            if not self.history:
                self._say("Nothing to undo in this browser.")
                return
            last = self.history[-1]
            self._act(lambda: self.app.session.undo(last, author), undo=True)
            if last.segment_ids:
                self.show(last.segment_ids[0])

    def proposal(self, segment_id: str) -> tuple[str | None, str]:
        """The label Accept confirms, and where it comes from: the current label (source or a
        person), else the model's suggestion, else this page's previous label."""
        queue = self.app.queue
        current = queue.labels.get(segment_id)
        if current is not None:
            origin = queue.label_origins.get(segment_id, "")
            return current, "the source" if origin.startswith("source") else "current"
        suggestion = queue.suggestions.get(segment_id)
        if suggestion is not None:
            return suggestion[0], f"model ({suggestion[1]:.2f})"
        previous = next((a.labels[-1] for a in reversed(self.history) if a.labels[-1]), None)
        return previous, "your previous label" if previous else "nothing"

    def review(self, verdict: str) -> None:
        with self.lock:
            author = self._author()
            if author is None or self.current is None:
                return
            if self.app.queue.row(self.current).kind != "contact":
                self._say("Accept and reject apply to contact segments.", error=True)
                return
            segment = self.current
            session = self.app.session
            if verdict == "accept":
                proposed, _origin = self.proposal(segment)
                done = self._act(lambda: session.accept(segment, author, proposed))
            else:
                done = self._act(lambda: session.reject(segment, author))
            if done and self.advance.value:  # a refused action stays on its segment
                self._advance_past(segment)

    # ---------------------------------------------------------------- contact boundaries
    def _on_nudge(self, edge: int, way: int) -> Callable[[Any], None]:
        return lambda _event: self.nudge(edge, way)

    def nudge(self, edge: int, way: int) -> None:
        """Move the start (edge 0) or end (edge 1) of the boundaries by NUDGE_S seconds."""
        with self.lock:
            if self.current is None or self.app.queue.row(self.current).kind != "contact":
                return
            rate = self.app.views.log(self.app.queue.row(self.current).log_id).rate_hz
            step, sample = max(NUDGE_S, 1 / rate), 1 / rate
            low, high = (float(v) for v in self.bounds.value)
            if edge == 0:
                low = min(max(low + way * step, self.bounds.min), high - sample)
            else:
                high = max(min(high + way * step, self.bounds.max), low + sample)
            self.bounds.value = (low, high)  # type: ignore[misc]

    def _brushed(self) -> None:
        """A drag across a plot (reported by the page as GEN|LOW|HIGH, in plot time) sets
        the boundaries of the contact shown."""
        parts = self.brush.value.split("|")
        with self.lock:
            if len(parts) != 3 or parts[0] != self.gen or self.current is None:
                return
            if self.app.queue.row(self.current).kind != "contact":
                return
            try:
                low, high = float(parts[1]) - self._offset, float(parts[2]) - self._offset
            except ValueError:
                return
            low, high = max(low, self.bounds.min), min(high, self.bounds.max)
            if high > low:
                self.bounds.value = (low, high)  # type: ignore[misc]

    def _bounds_moved(self) -> None:
        if self._setting_bounds:
            return
        with self.lock:
            self._show_bounds()
            self._shade()

    def _shade(self) -> None:
        """The shading of every plot follows the boundaries: a new span in the sync element
        (the page redraws the charts; no plot data is sent)."""
        low, high = (float(v) + self._offset for v in self.bounds.value)
        self._span = (low, high)
        self.sync.content = self._sync_html()

    def _show_bounds(self) -> None:
        if self.current is None:
            return
        row = self.app.queue.row(self.current)
        rate = self.app.views.log(row.log_id).rate_hz
        low, high = (float(v) for v in self.bounds.value)
        was_low, was_high = row.start_index / rate, row.end_index / rate
        moved = (
            f" (moved: start {1e3 * (low - was_low):+.0f} ms, "
            f"end {1e3 * (high - was_high):+.0f} ms; save with [S])"
            if (round(low * rate), round(high * rate)) != (row.start_index, row.end_index)
            else ""
        )
        self.bounds_info.content = (
            f"start **{low:.3f} s** · end **{high:.3f} s** · {1e3 * (high - low):.0f} ms{moved}"
        )

    def save_bounds(self) -> None:
        with self.lock:
            author = self._author()
            if author is None or self.current is None:
                return
            row = self.app.queue.row(self.current)
            if row.kind != "contact":
                self._say("Boundaries apply to contact segments.", error=True)
                return
            log = self.app.views.log(row.log_id)
            low, high = self.bounds.value
            start = round(float(low) * log.rate_hz)
            end = round(float(high) * log.rate_hz)
            holder: dict[str, SegmentRow] = {}

            def correct() -> Action:
                action, new = self.app.session.correct(row.segment_id, start, end, author)
                holder["new"] = new
                return action

            self._act(correct)
            if "new" in holder:
                self.order_ids.insert(
                    self.order_ids.index(row.segment_id) + 1, holder["new"].segment_id
                )
                self.show(holder["new"].segment_id)

    def _act(self, action: Callable[[], Action], undo: bool = False) -> bool:
        """Run `action`; True when it was saved (the status line says which it was)."""
        self._say("Saving…")
        try:
            done = action()
        except TerrainlogError as exc:
            self._say(f"Not saved: {exc}", error=True)
            return False
        except Exception as exc:  # the store failed: say so, never pretend
            self._say(f"Not saved: {type(exc).__name__}: {exc}", error=True)
            return False
        if undo:
            self.history.pop()
        else:
            self.history.append(done)
        if self.claimed in done.segment_ids:  # its claim lingers until others read this
            self._claim_labelled_at = done.time.timestamp()
        stamp = done.time.astimezone().strftime("%H:%M:%S")
        self._say(f"Saved: {done.summary()} at {stamp} ({len(done.event_ids)} events in the store)")
        self.labels_changed()  # this view, under its own lock
        self.app.labels_changed(skip=self)  # the others, by the notifier
        return True

    def _advance_past(self, segment_id: str) -> None:
        if segment_id in self.order_ids:
            self._move(self.order_ids.index(segment_id), 1)

    def _say(self, text: str, error: bool = False) -> None:
        self.status.content = text + (" ⚠" if error else "")

    # ---------------------------------------------------------------- redrawing
    def notified(self, what: str) -> None:
        """A note of the server's `Notifier` (delivered with this view's lock held)."""
        if what == "labels":
            self.labels_changed()
        elif what == "terrains":
            self.terrains_changed()
        elif what == "claim":
            self.claim_lost()

    def claim_lost(self) -> None:
        """Another page took this page's segment while this server could not renew its
        claim: say who, as when a page is sent to a held segment."""
        with self.lock:
            if self.current is None:
                return
            other = self.app.claims.holder_of(self.current)
            if other is None or other.holder == self.holder:
                return
            self.claimed, self.held_by = None, other.author or "another page"
            self._update_info(self.app.queue.row(self.current))

    def labels_changed(self) -> None:
        with self.lock:
            self._update_progress()
            if self.current is not None:
                row = self.app.queue.row(self.current)
                self._update_info(row)
                self._colour_scene(row)

    def _update_progress(self) -> None:
        queue = self.app.queue
        labelled, total, counts = queue.progress()
        reviewed = queue.reviewed()
        per = ", ".join(f"{label} {n}" for label, n in counts) or "none yet"
        self.progress.content = (
            f"reviewed by people: {reviewed} of {total} ({100 * reviewed / max(total, 1):.1f}%)"
            f"  \n{labelled} of {total} labelled (source and people)  \n"
            f"{per}  \nthis view: {len(self.order_ids)} segments{self._pace(total - reviewed)}"
        )

    def _pace(self, left: int) -> str:
        """This page's labelling rate over its last ten minutes, and the time left at it."""
        now = time.time()
        recent = [a for a in self.history if now - a.time.timestamp() < 600]
        if len(recent) < 2:
            return ""
        span_min = max((now - recent[0].time.timestamp()) / 60, 1 / 60)
        rate = sum(len(a.segment_ids) for a in recent) / span_min
        return f"  \nyou: {rate:.1f} segments/min · about {left / rate:.0f} min left at that pace"

    def _update_info(self, row: SegmentRow) -> None:
        queue = self.app.queue
        log = self.app.views.log(row.log_id)
        start_s = row.start_index / log.rate_hz
        end_s = row.end_index / log.rate_hz
        label = queue.labels.get(row.segment_id)
        by = queue.label_authors.get(row.segment_id, "")
        suggestion = queue.suggestions.get(row.segment_id)
        place = self.order_ids.index(row.segment_id) + 1 if row.segment_id in self.order_ids else 0
        distance = (
            f"  \ndistance {row.start_m:.3f} to {row.end_m:.3f} m"
            if row.start_m is not None and row.end_m is not None
            else ""
        )
        model = f"{suggestion[0]} ({suggestion[1]:.2f})" if suggestion else "none"
        model += self._estimated(row.segment_id)
        conflict = queue.conflicts.get(row.segment_id)
        extra = ""
        if conflict:
            extra += "  \n⚠ people disagree: " + " · ".join(f"{a} {lb}" for a, lb in conflict)
        if self.held_by:
            extra += f"  \n⚠ {self.held_by} has this segment open on another page"
        if row.segment_id in queue.cleared:
            extra += "  \nreviewed: label cleared (rejected or replaced)"
        self.info.content = (
            f"**{row.log_name}** · {row.kind} {row.member} · {place} of {len(self.order_ids)}"
            f"{f' · detector {row.detector}' if row.kind == 'contact' else ''}  \n"
            f"segment `{row.segment_id}`  \n"
            f"t = {start_s:.6f} to {end_s:.6f} s ({end_s - start_s:.6f} s, "
            f"{row.samples} samples){distance}  \n"
            f"label: **{label or 'unlabelled'}**{f' by {by}' if label else ''} · "
            f"source: {row.source_label or 'none'} · model: {model}{extra}"
        )

    def _estimated(self, segment_id: str) -> str:
        """The attributes the model estimated for the segment, with their units (" · softness
        0.42 [1] · …"), or "" when it estimated none."""
        estimates = self.app.queue.estimates.get(segment_id)
        if not estimates:
            return ""
        known = self.app.session.taxonomy.attributes
        return "".join(
            f" · {name} {value:.2f}"
            + (f" {known[name].unit}" if name in known and known[name].unit != "1" else "")
            for name, value in sorted(estimates.items())
        )

    def _channels_for(self, row: SegmentRow) -> list[str]:
        available = self.app.views.channels(row.log_id)
        for i, channel in enumerate(available):
            if channel not in self.shown_channels:
                self.shown_channels[channel] = i < DEFAULT_CHANNELS
                with self.channel_folder:
                    box = self.client.gui.add_checkbox(
                        channel, initial_value=self.shown_channels[channel]
                    )
                box.on_update(self._on_channel(channel))
                self._channel_boxes[channel] = box
        return [c for c in available if self.shown_channels.get(c)]

    def _on_channel(self, channel: str) -> Callable[[Any], None]:
        def toggled(_event: Any) -> None:
            with self.lock:
                self.shown_channels[channel] = bool(self._channel_boxes[channel].value)
                if self.current is not None:
                    self._update_plots(self.app.queue.row(self.current))

        return toggled

    def _groups(self, row: SegmentRow) -> list[PlotGroup]:
        log = self.app.views.log(row.log_id)
        channels = {
            name: (list(info.fields), list(info.units))
            for name, info in log.channels.items()
            if name != "source_label"
        }
        shown = self._channels_for(row)
        contact = row.kind == "contact"
        return plot_groups(
            channels,
            shown,
            member=row.member if contact else "",
            detector=row.detector if contact else "",
        )

    def _window_of(self, row: SegmentRow, groups: list[PlotGroup]) -> SegmentWindow:
        wanted = list(dict.fromkeys(g.channel for g in groups))
        context = max(int(row.samples * self.app.context_fraction), 1)
        return self.app.views.window(row.log_id, row.start_index, row.end_index, wanted, context)

    def _read_ahead(self, segment_id: str) -> None:
        """Read the window of the segment after `segment_id` now, so N finds it ready."""
        with contextlib.suppress(Exception):
            with self.lock:
                ids = self.order_ids
                if segment_id not in ids or len(ids) < 2:
                    return
                row = self.app.queue.row(ids[(ids.index(segment_id) + 1) % len(ids)])
                groups = self._groups(row)
            self._window_of(row, groups)

    def _update_plots(self, row: SegmentRow) -> None:
        groups = self._groups(row)
        window = self._window_of(row, groups)
        log = self.app.views.log(row.log_id)
        times = window.times_s
        self._offset = (float(times[0]) - window.first / log.rate_hz) if len(times) else 0.0
        low = row.start_index / log.rate_hz + self._offset
        high = row.end_index / log.rate_hz + self._offset
        self._span = (low, high)
        self._suggest(row)
        self._x0 = float(times[0]) if len(times) else 0.0
        keys = {g.key for g in groups}
        for key in list(self._plots):
            if key not in keys:
                self._plots.pop(key).handle.remove()
        for order, group in enumerate(groups):
            fields, values = window.series.get(group.channel, ([], np.empty((0, len(times)))))
            rows = [fields.index(f) for f in group.fields if f in fields]
            chosen = values[rows] if rows else np.full((len(group.fields), len(times)), np.nan)
            self._draw(group, order, (times, *chosen))

    def _suggest(self, row: SegmentRow) -> None:
        """The model band of the plots for `row`: colour, height and the line above them."""
        suggestion = self.app.queue.suggestions.get(row.segment_id)
        if suggestion is None:
            self._band_colour, self._band_confidence = "", 0.0
            self.band_legend.content = ""
            return
        label, confidence = suggestion
        rgb = self.app.colours.get(label, UNLABELLED)
        self._band_colour = "rgba({},{},{},0.8)".format(*rgb)
        self._band_confidence = 0.5 if not math.isfinite(confidence) else max(confidence, 0.02)
        sure = "confidence unknown" if not math.isfinite(confidence) else f"{confidence:.2f}"
        self.band_legend.content = (
            f'<div style="font-size:0.85em">model suggests <span style="background:'
            f'{_hex(rgb)};color:white;padding:0 4px">{html.escape(label)}</span> ({sure}): '
            "the coloured strip along the segment's top, as tall as the confidence</div>"
        )

    def _draw(self, group: PlotGroup, order: int, data: tuple[Any, ...]) -> None:
        """Plot `group`: new data into its chart when it has one with the same series."""
        plot = self._plots.get(group.key)
        if plot is not None and plot.fields == group.labels:
            plot.handle.data = data  # in place: the chart stays, its data changes
            return
        if plot is not None:
            plot.handle.remove()
        series = (
            {"label": "s"},
            *(
                {
                    "label": label,
                    "stroke": SIGNAL_PALETTE[i % len(SIGNAL_PALETTE)],
                    "width": 2 if group.defining else 1,
                }
                for i, label in enumerate(group.labels)
            ),
        )  # the segment and the model's strip: drawn by the page from the sync element
        with self.plot_folder:
            handle = self.client.gui.add_uplot(
                data,
                series,  # type: ignore[arg-type]
                title=group.key,
                scales={"x": {"time": False}},
                axes=({"label": "s since the log's start"}, {"label": group.unit}),
                cursor={
                    "drag": {"x": True, "y": False, "setScale": False},
                    "sync": {"key": CURSOR_SYNC},  # one crosshair across the plots
                },
                height=PLOT_HEIGHT,
                order=order,
            )
        self._plots[group.key] = _Plot(group.labels, handle)

    def _update_overview(self, row: SegmentRow) -> None:
        """The whole-log strip: the log's first plotted channel, sent once per log and
        channel (the page draws the segment's mark from the sync element)."""
        channels = self._channels_for(row) or self.app.views.channels(row.log_id)
        if not channels:
            return
        overview = self.app.views.overview(row.log_id, channels[0])
        with self.lock:
            if self.current != row.segment_id:
                return
            key = (row.log_id, overview.channel)
            if key == self._strip_key:
                return
            self._strip_key = key
            self._overview_plot.data = (overview.times_s, overview.values)
            # the whole log on x: viser would keep the placeholder's x range otherwise
            self._overview_plot.scales = {
                "x": {"time": False, "range": [0.0, float(overview.duration_s)]}
            }
            self.strip_info.content = (
                f"{row.log_name}: {overview.channel}/{overview.field}, {overview.duration_s:.1f} s"
            )

    def _update_bounds(self, row: SegmentRow) -> None:
        log = self.app.views.log(row.log_id)
        rate = log.rate_hz
        context = max(int(row.samples * self.app.context_fraction), 1)
        lo = max(row.start_index - context, 0) / rate
        hi = min(row.end_index + context, log.sample_count) / rate
        self.contact_folder.visible = row.kind == "contact"
        self.bounds_folder.visible = row.kind == "contact"
        if row.kind != "contact":
            return  # hidden: no slider messages on a switch between patches or windows
        self._setting_bounds = True
        try:
            self.bounds.min, self.bounds.max = lo, hi
            self.bounds.step = 1 / rate
            self.bounds.value = (row.start_index / rate, row.end_index / rate)  # type: ignore[misc]
        finally:
            self._setting_bounds = False
        self._show_bounds()
        proposed, origin = self.proposal(row.segment_id)
        self.proposal_info.content = (
            f"Accept [A] confirms **{proposed}** ({origin})"
            if proposed
            else "No label to accept yet: press a terrain key first"
        )

    def _scene_later(self, row: SegmentRow) -> None:
        """The path of a log seen the first time: computed off the switch, drawn after."""
        with contextlib.suppress(Exception):
            self.app.views.path(row.log_id)
            with self.lock:
                if self.current == row.segment_id:
                    self._update_scene(row)

    def _update_scene(self, row: SegmentRow) -> None:
        scene = self.client.scene
        path = self.app.views.cached_path(row.log_id)
        if path is None:
            self.app.background.submit(self._scene_later, row)
            return
        if self.marker_log != row.log_id:
            for marker in self._markers.values():
                marker.remove()
            self._markers.clear()
            self._marker_looks.clear()
            self.marker_log = row.log_id
        rows = self.app.queue.of_log(row.log_id)
        near = sorted(rows, key=lambda r: abs(r.start_index - row.start_index))[:MAX_MARKERS]
        keep = {r.segment_id for r in near}
        for segment_id in list(self._markers):
            if segment_id not in keep:
                self._markers.pop(segment_id).remove()
                self._marker_looks.pop(segment_id, None)
        for r in near:
            if r.segment_id not in self._markers:
                x, y = path.at((r.start_index + r.end_index) / 2)
                marker = scene.add_icosphere(
                    f"/markers/{r.segment_id}",
                    radius=0.04,
                    subdivisions=MARKER_SUBDIVISIONS,
                    color=UNLABELLED,
                    position=(x, y, 0.0),
                    cast_shadow=False,
                    receive_shadow=False,
                )
                marker.on_click(self._on_marker(r.segment_id))
                self._markers[r.segment_id] = marker
        self._colour_scene(row)
        x, y = path.at((row.start_index + row.end_index) / 2)
        if (
            self._looking_at is not None
            and np.hypot(x - self._looking_at[0], y - self._looking_at[1]) < CAMERA_KEEP_M
            and self._looking_at[2] == row.log_id
        ):
            return  # the segment is near what the camera shows: no jump
        self._looking_at = (x, y, row.log_id)
        self.client.camera.position = (x - 1.0, y - 1.0, 1.5)
        self.client.camera.look_at = (x, y, 0.0)

    def _on_marker(self, segment_id: str) -> Callable[[Any], None]:
        def clicked(_event: Any) -> None:
            with self.lock:
                if segment_id not in self.order_ids:
                    self.order_ids.append(segment_id)
                self.show(segment_id)

        return clicked

    def _marker_look(self, segment_id: str, shown: bool) -> tuple[tuple[int, int, int], float]:
        """(colour, scale) of a segment's marker: its label's colour; else, pale and small,
        the model's suggestion; else grey. The shown segment's marker is large."""
        queue = self.app.queue
        label = queue.labels.get(segment_id)
        suggestion = queue.suggestions.get(segment_id)
        if label:
            colour, scale = self.app.colours.get(label, UNLABELLED), 1.0
        elif suggestion is not None and suggestion[0] in self.app.colours:
            colour = suggestion_colour(self.app.colours[suggestion[0]], suggestion[1])
            scale = SUGGESTED_SCALE
        else:
            colour, scale = UNLABELLED, 1.0
        return colour, 2.5 if shown else scale

    def _colour_scene(self, row: SegmentRow) -> None:
        """Colour markers and path by label; only what changed is sent to the browser."""
        labels = self.app.queue.labels
        for segment_id, marker in self._markers.items():
            look = self._marker_look(segment_id, segment_id == row.segment_id)
            if self._marker_looks.get(segment_id) != look:
                marker.color, marker.scale = look
                self._marker_looks[segment_id] = look
        path = self.app.views.cached_path(row.log_id)
        if path is None or len(path.xy) < 2:
            return
        state = (row.log_id, self.app.queue.labels_version, len(self.app.queue))
        if state == self._path_state:
            return  # neither the log nor its labels changed: the path's colours stand
        self._path_state = state
        rows = sorted(self.app.queue.of_log(row.log_id), key=lambda r: r.start_index)
        starts = np.array([r.start_index for r in rows])
        ends = np.array([r.end_index for r in rows])
        palette = [self.app.colours.get(labels.get(r.segment_id, ""), UNLABELLED) for r in rows]
        drawn = np.unique(np.linspace(0, len(path.xy) - 1, PATH_SEGMENTS + 1).astype(np.int64))
        indices = path.indices[drawn]
        which = np.searchsorted(starts, indices[:-1], side="right") - 1
        covered = (which >= 0) & (indices[:-1] < ends[np.maximum(which, 0)])
        table = np.array([*palette, UNLABELLED], dtype=np.uint8)  # last row: not covered
        colours = table[np.where(covered, which, len(palette))]
        key = (row.log_id, colours.tobytes())
        if key == self._path_key:
            return
        self._path_key = key
        xy = path.xy[drawn]
        points = np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)
        self.client.scene.add_line_segments(
            "/path",
            points=np.stack([points[:-1], points[1:]], axis=1),
            colors=np.stack([colours, colours], axis=1),
            thickness=3.0,
            thickness_units="screen",
        )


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
