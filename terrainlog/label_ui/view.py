"""One browser's page (`ClientView`): its panels, its lock, the segment it shows, and the
page's sync (keys act only on a segment whose plots the page has drawn, see page.py).

The view is the one place that decides what a change does to the panels: `show` (a segment
opens), `saved` (this page saved a label) and `notified` (the server's `Notifier`: labels
saved elsewhere, the taxonomy grown, a claim lost). The panels (`panels/`) own their GUI
handles and their state and are called with this view's lock held, on this view's thread;
a panel never calls another view (the deadlock rule at the top of app.py).
"""

from __future__ import annotations

import contextlib
import secrets
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import viser

from terrainlog.label_ui.page import (
    LAYOUT_LABEL,
    SYNC_LABEL,
    parse_ack,
    parse_layout,
    script_html,
    sync_html,
)
from terrainlog.label_ui.panels import (
    LabellingPanel,
    PathPanel,
    QueuePanel,
    ReviewPanel,
    SegmentPanel,
    SignalsPanel,
    SpansPanel,
)
from terrainlog.label_ui.session import Action
from terrainlog.label_ui.watch import ViewLock

if TYPE_CHECKING:
    from terrainlog.label_ui.app import LabelApp

__all__ = ["COLOUR_LEGEND", "CONTROLS_PX", "KEY_WAIT_S", "ClientView"]

CONTROLS_PX = 400  # the control panel, docked left
MIN_SIGNALS_PX = 480  # the signals panel is never narrower than this
# A key that reaches the server before the page's acknowledgement of the plots (the two
# travel on their own paths) waits this long for it; a key still waiting then is refused.
# Generous: on a loaded machine the acknowledgement has come over a second after the key.
KEY_WAIT_S = 3.0
COLOUR_LEGEND = (
    "**Path and markers**: a terrain's colour is a label; pale and small, the model's "
    "suggestion (paler: less confident); grey: unlabelled; the large marker is the segment "
    "shown.  \n**Plots**: the grey shading between dark edges is the segment; the coloured "
    "strip along its top is the model's suggestion, as tall as its confidence."
)


class ClientView:
    """One browser's page: its panels, the segment it shows and the page's sync."""

    author: Any
    sync: Any
    sync_input: Any
    layout_input: Any

    def __init__(self, app: LabelApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        self.current: str | None = None
        self.lock = ViewLock(f"view {client.client_id}'s lock")
        self.opened_at = time.time()  # labels after this are skipped when moving on
        self.holder = f"{app.server_id}/{client.client_id}"
        self._nonce = secrets.token_hex(3)  # generations of this view, not of an earlier one
        self._count = 0
        self.gen = ""  # what the page must draw before a key acts (`publish`)
        self.acked = ""  # the last generation the page says it drew
        self.ignored_keys = 0
        self._waiting_key: tuple[Callable[[Any], None], Any, str] | None = None
        self.queue_panel = QueuePanel(self)
        self.segment_panel = SegmentPanel(self)
        self.signals_panel = SignalsPanel(self)
        self.path_panel = PathPanel(self)
        self.labelling_panel = LabellingPanel(self)
        self.spans_panel = SpansPanel(self)
        self.review_panel = ReviewPanel(self)

    # ---------------------------------------------------------------- what others read
    @property
    def order_ids(self) -> list[str]:
        return self.queue_panel.ids

    @property
    def history(self) -> list[Action]:
        return self.labelling_panel.history

    @property
    def shown_channels(self) -> dict[str, bool]:
        return self.signals_panel.shown_channels

    @property
    def _channel_boxes(self) -> dict[str, Any]:  # bench/label_ui.py ticks every channel
        return self.signals_panel.channel_boxes

    @property
    def _plots(self) -> dict[str, Any]:  # bench/label_ui.py counts the plots
        return self.signals_panel.plots

    @property
    def claimed(self) -> str | None:
        return self.segment_panel.claimed

    def author_name(self) -> str:
        return str(self.author.value).strip()

    # ---------------------------------------------------------------- building the page
    def build(self) -> None:
        gui = self.client.gui
        with self.lock:
            gui.main_panel.dock_left()
            gui.main_panel.set_width(CONTROLS_PX)
            labelling = self.labelling_panel

            def above_plots() -> None:
                self.segment_panel.build_alert()
                labelling.build_review()

            self.signals_panel.build(above=above_plots, below=labelling.build_bounds)
            with gui.add_folder("Labeller"):
                self.author = gui.add_text("Author", initial_value=self.app.author)
                self.author.on_update(lambda _: self._author_typed())
                self.queue_panel.build_progress()
                self.path_panel.build_control()
                self.layout_input = gui.add_text(LAYOUT_LABEL, initial_value="")
                self.layout_input.on_update(lambda _: self._on_layout())
            with gui.add_folder("Segment"):
                gui.add_html(script_html())  # the page script, sent once
                self.sync = gui.add_html(self.sync_html())
                self.sync_input = gui.add_text(SYNC_LABEL, initial_value="")
                self.sync_input.on_update(lambda _: self._on_ack())
                self.segment_panel.build()
            self.labelling_panel.build_keys()
            self.spans_panel.build()
            self.review_panel.build()
            self.queue_panel.build()
            self.labelling_panel.build_options()
            with gui.add_folder("Hotkeys", expand_by_default=False):
                gui.add_markdown(self.labelling_panel.hotkey_help())
            with gui.add_folder("Colours", expand_by_default=False):
                gui.add_markdown(COLOUR_LEGEND)
            self.signals_panel.build_channels()
            self.segment_panel.commands()
            self.labelling_panel.commands()
            self.path_panel.build()
            self.queue_panel.reorder()
            self.labelling_panel.recall()

    # ---------------------------------------------------------------- what happens when
    def show(self, segment_id: str | None, claim_or_skip: bool = False) -> bool:
        """Open `segment_id`: its plots, its place on the path, its label. With
        `claim_or_skip`, only if this page can claim it; True when it was opened."""
        segments = self.segment_panel
        with self.lock:
            if segment_id is not None:
                claimed = segments.claim(segment_id)
                if claim_or_skip and not claimed:
                    return False
            else:
                segments.release_claim()
            self.current = segment_id
            self.path_panel.shows += 1
            if segment_id is None:
                segments.show_none()
                self.queue_panel.update_progress()
                self.publish()
                return True
            row = self.app.queue.row(segment_id)
            with self.client.atomic():  # one batch, applied by the page at once
                self.signals_panel.update_plots(row)
                self.spans_panel.shown(row)  # a span of another log goes
                self.review_panel.shown()
                self.labelling_panel.update_bounds(row)
                self.path_panel.pending = row  # the path, strip and read-ahead: once drawn
                self.queue_panel.update_progress()
                self.publish()
                segments.update_info(row)  # last: the text never runs ahead of the plots
            self.client.flush()  # sent now, not at the end of viser's message window
            return True

    def open_segment(self, segment_id: str) -> None:
        """Show `segment_id` (a search hit, a strip click, a typed id), kept in this view's
        order so N and P go on from it."""
        with self.lock:
            if segment_id in self.app.queue and segment_id != self.current:
                if segment_id not in self.queue_panel.ids:
                    self.queue_panel.ids.append(segment_id)
                self.show(segment_id)

    def step(self, delta: int) -> None:
        self.segment_panel.step(delta)

    def label(self, terrain: str) -> None:
        self.labelling_panel.label(terrain)

    def saved(self) -> None:
        """This page saved a label action: it redraws now, the others hear of it."""
        self.labels_changed()  # this view, under its own lock
        self.app.labels_changed(skip=self)  # the others, by the notifier

    def notified(self, what: str) -> None:
        """A note of the server's `Notifier` (delivered with this view's lock held)."""
        with self.lock:
            if what == "labels":
                self.labels_changed()
            elif what == "terrains":
                self.labelling_panel.terrains_changed()
            elif what == "claim":
                self.segment_panel.claim_lost()
            elif what == "segments":  # a log ingested since: the queue grew
                self.queue_panel.segments_changed()

    def labels_changed(self) -> None:
        """What labels show, redrawn: the progress, the segment's text, the path's colours,
        the review's figures (in reviewer mode)."""
        with self.lock:
            self.queue_panel.update_progress()
            if self.current is not None:
                row = self.app.queue.row(self.current)
                self.segment_panel.update_info(row)
                self.path_panel.colour(row)
            self.review_panel.labels_changed()

    # ---------------------------------------------------------------- claims (the server's)
    def claim_key(self) -> tuple[str, str, str]:
        return self.segment_panel.claim_key()

    def release_claim(self) -> None:
        self.segment_panel.release_claim()

    # ---------------------------------------------------------------- keys and the page
    def keys_ready(self) -> bool:
        """True when the page said it drew what the server last published."""
        return self.acked == self.gen

    def keyed(self, act: Callable[[Any], None]) -> Callable[[Any], None]:
        """`act` for a hotkey: done only when the page drew the segment it would act on;
        either way the page gets a new generation, its answer to the key. A key that comes
        before the page's acknowledgement of what the server published last waits for it
        (`KEY_WAIT_S`, one key at a time): the page lets a key through only once it has
        drawn, but its acknowledgement can arrive after the key."""

        def run(event: Any) -> None:
            with self.lock:
                if self.keys_ready():
                    self._act(act, event)
                elif self._waiting_key is None:
                    self._waiting_key = (act, event, self.gen)
                    timer = threading.Timer(KEY_WAIT_S, self._key_lapsed, args=(self.gen,))
                    timer.daemon = True
                    timer.start()
                    return  # answered once the acknowledgement comes, or refused
                else:
                    self.ignored_keys += 1
                self.publish()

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
            self.publish()
        elif self.keys_ready():
            self._waiting_key = None
            self._act(act, event)
            self.publish()

    def _act(self, act: Callable[[Any], None], event: Any) -> None:
        """`act` on a key's `event`. A failure is printed (with its traceback, on the
        server's stderr) and said on the page; either way the caller publishes, so the page
        gets its answer to the key and never waits for good."""
        try:
            act(event)
        except Exception as exc:
            traceback.print_exc()
            with contextlib.suppress(Exception):
                self.labelling_panel.say(
                    f"Not done: {type(exc).__name__}: {exc} (the server's log has the details)",
                    error=True,
                )

    def _key_lapsed(self, gen: str) -> None:
        if self not in self.app.clients():
            return  # the browser left meanwhile
        with contextlib.suppress(Exception), self.lock:  # suppress: one leaving just now
            if self._waiting_key is not None and self._waiting_key[2] == gen:
                self._waiting_key = None
                self.ignored_keys += 1
                self.publish()

    def sync_html(self) -> str:
        signals = self.signals_panel
        brush = self.current is not None and self.app.queue.row(self.current).kind == "contact"
        return sync_html(
            self.gen,
            signals.x0,
            signals.plot_ids(),
            self.labelling_panel.keys(),
            self.current or "",
            refused=self.ignored_keys,
            brush=brush,
            strip=signals.strip_id(),
            mark=signals.strip_mark(),
            suggest=signals.band_colour,
            span=signals.span,
            confidence=signals.band_confidence,
        )

    def resync(self) -> None:
        """The sync element anew, same generation (a new shading: no key waits for it)."""
        self.sync.content = self.sync_html()

    def publish(self) -> None:
        """A new generation: keys wait until the page has drawn the plots sent before it."""
        self._count += 1
        self.gen = f"{self._nonce}-{self._count}"
        self.resync()

    def _author_typed(self) -> None:
        with self.lock:
            self.labelling_panel.recall()

    def _on_layout(self) -> None:
        """The page's window size and the 3D path's mode (on load and on each change): the
        signals panel takes the width the path leaves, its rows the window's height."""
        layout = parse_layout(self.layout_input.value)
        if layout is None:
            return
        mode, width, height = layout
        with self.lock:
            path_px = self.path_panel.set_mode(mode)
            signals = self.signals_panel
            signals.resize(max(width - CONTROLS_PX - path_px, MIN_SIGNALS_PX))
            taller = height != signals.window[1]
            signals.window = (width, height)
            if taller and self.current is not None:
                signals.update_plots(self.app.queue.row(self.current))  # rows to fit
                self.resync()  # the same segment, new rows: no new generation, keys go on

    def _on_ack(self) -> None:
        gen, author, segment = parse_ack(self.sync_input.value)
        with self.lock:
            shown = self.author_name()
            if author and author != shown:
                self.author.value = author  # the page's name (its address) wins
                if shown:
                    self.labelling_panel.say(
                        f"Author {author}, from this page's address (the server's: {shown})."
                    )
            self.labelling_panel.recall()  # the author is known now
            if not self.acked and segment and segment != self.current and segment in self.app.queue:
                self.acked = gen
                self.show(segment)  # a reconnected page goes on where it was
                self._settle_waiting_key()
                return
            self.acked = gen
            row = self.path_panel.pending
            self.path_panel.drawn()
            if row is not None and row.segment_id == self.current:
                # the plots are drawn: only now what the page does not wait for, so nothing
                # competes with the switch's answer for the interpreter or the page
                self.app.background.submit(self.signals_panel.update_overview, row)
                self.app.background.submit(self.signals_panel.read_ahead, row.segment_id)
            self._settle_waiting_key()
