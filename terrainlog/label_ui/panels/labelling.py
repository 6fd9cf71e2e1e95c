"""The labelling panel: terrain keys and buttons, undo, the label options (other and new
terrains, run length, attributes, note), contact review (accept, reject) and contact
boundaries (slider, nudges, a drag across a plot, save); the status line says what was
saved.

Undo (U) takes back the page author's own last action, and again and again further back:
a label, a run, a span, an accept or reject, a correction or a review's settling. The
history is this page's actions, and, once an author is known, that author's earlier actions
read from the store (`LabelSession.recent_actions`, on a background thread), so that
after a restart of the server, a reload or on a new page U goes on where the author left
off, and the status line says what they saved last. Only the author's own actions are
undone, never another author's; a segment someone relabelled since keeps its label and
the status line says so."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from datetime import datetime
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import SegmentRow
from terrainlog.label_ui.session import Action

__all__ = ["BRUSH_LABEL", "COMMAND_KEYS", "HOTKEYS", "NUDGE_S", "LabellingPanel"]

HOTKEYS = tuple("123456789")
COMMAND_KEYS = "npuarzxcvs"  # next, previous, undo, accept, reject, four nudges, save
NUDGE_S = 0.01  # one boundary key moves an edge this far (at least one sample)
BRUSH_LABEL = "tlbrush"  # the hidden input a drag on a plot reports its region through
NOTHING_YET = "Nothing saved yet in this browser."
ACCEPT = "Accept contact [A]"
REVIEW_BUTTONS = (ACCEPT, "Reject contact [R]")
NUDGES = (
    ("Start earlier [Z]", "Z", 0, -1),
    ("Start later [X]", "X", 0, 1),
    ("End earlier [C]", "C", 1, -1),
    ("End later [V]", "V", 1, 1),
)


def stored(events: int) -> str:
    """How many label events a save wrote, for the status line."""
    return f"{events} event{'s' if events != 1 else ''} in the store"


class LabellingPanel(Panel):
    """Label actions and their undo history (`history`: this page's actions and those its
    authors made before, read from the store; `rebuilt` counts the reads shown)."""

    status: Any
    contact_folder: Any
    proposal_info: Any
    other: Any
    new_terrain: Any
    run_length: Any
    advance: Any
    attach: Any
    attribute_inputs: dict[str, Any]
    note: Any
    bounds_folder: Any
    bounds_info: Any
    bounds: Any
    brush: Any

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.history: list[Action] = []  # this page's actions and its authors' earlier ones
        self.rebuilt = 0  # authors whose earlier actions were read (tests wait on it)
        self._read_for: set[str] = set()  # authors whose earlier actions were asked for
        self._undone: set[str] = set()  # event ids of actions this page undid
        self._own_status = False  # the status line says what this page did
        self._last_shown: tuple[str, int, int, int | None] | None = None  # what it said last
        self.terrain_buttons: dict[str, Any] = {}
        self._setting_bounds = False

    # ---------------------------------------------------------------- building
    def build_keys(self) -> None:
        """The Label folder: terrain buttons and keys, undo, the status line."""
        gui, app = self.gui, self.app
        with gui.add_folder("Label"):
            for terrain, key in zip(app.terrains, HOTKEYS, strict=False):
                button = gui.add_button(f"{terrain} [{key}]", color=app.colours[terrain])
                button.on_click(self._on_terrain(terrain))
                self.terrain_buttons[terrain] = button
                command = gui.add_command(f"Label {terrain}", hotkey=key)  # type: ignore[arg-type]
                command.on_trigger(self.view.keyed(self._on_terrain(terrain)))
            if len(app.terrains) > len(HOTKEYS):
                gui.add_markdown("More terrains: *Label options → Other terrain*")
            gui.add_button("Undo [U]").on_click(lambda _: self.undo())
            self.status = gui.add_markdown(f"{NOTHING_YET}")

    def build_review(self) -> None:
        """The contact review, in the signals panel over the plots (in view with them):
        accept, reject, what Accept confirms and the boundaries' readout."""
        gui = self.gui
        self.contact_folder = gui.add_folder("Contact review")
        with self.contact_folder:
            verdicts = gui.add_button_group("Contact", REVIEW_BUTTONS)
            verdicts.on_click(
                lambda event: self.review("accept" if event.target.value == ACCEPT else "reject")
            )
            self.proposal_info = gui.add_markdown("")
            self.bounds_info = gui.add_markdown("")

    def build_options(self) -> None:
        gui, app = self.gui, self.app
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

    def build_bounds(self) -> None:
        """The contact boundaries folder (in the signals panel, under the plots)."""
        gui = self.gui
        self.bounds_folder = gui.add_folder("Contact boundaries (drag across a plot: set)")
        with self.bounds_folder:
            self.bounds = gui.add_multi_slider(
                "Boundaries (s)", min=0.0, max=1.0, step=0.001, initial_value=(0.25, 0.75)
            )
            self.bounds.on_update(lambda _: self._bounds_moved())
            for name, _key, edge, way in NUDGES:
                gui.add_button(name).on_click(self._on_nudge(edge, way))
            gui.add_button("Save boundaries [S]").on_click(lambda _: self.save_bounds())
            self.brush = gui.add_text(BRUSH_LABEL, initial_value="")
            self.brush.on_update(lambda _: self._brushed())

    def commands(self) -> None:
        keyed, gui = self.view.keyed, self.gui
        gui.add_command("Undo last label", hotkey="U").on_trigger(keyed(lambda _: self.undo()))
        gui.add_command("Accept contact", hotkey="A").on_trigger(
            keyed(lambda _: self.review("accept"))
        )
        gui.add_command("Reject contact", hotkey="R").on_trigger(
            keyed(lambda _: self.review("reject"))
        )
        for _name, key, edge, way in NUDGES:
            gui.add_command(f"Move edge {edge} by {way}", hotkey=key).on_trigger(  # type: ignore[arg-type]
                keyed(self._on_nudge(edge, way))
            )
        gui.add_command("Save boundaries", hotkey="S").on_trigger(
            keyed(lambda _: self.save_bounds())
        )

    def hotkey_help(self) -> str:
        terrains = ", ".join(
            f"{HOTKEYS[i]} {t}" for i, t in enumerate(self.app.terrains[: len(HOTKEYS)])
        )
        return (
            f"{terrains}  \nN next · P previous · U undo (again and again)  \n"
            "A accept the proposed label · R reject (contacts)  \n"
            "Z/X start earlier/later · C/V end earlier/later · S save boundaries  \n"
            "Keys act once the plots are drawn; a held key acts once. Ctrl+K: all commands."
        )

    def keys(self) -> str:
        """The keys the page holds back until the plots are drawn."""
        return "".join(HOTKEYS[: len(self.app.terrains)]) + COMMAND_KEYS

    def _on_terrain(self, terrain: str) -> Callable[[Any], None]:
        return lambda _event: self.label(terrain)

    # ---------------------------------------------------------------- labelling
    def author(self) -> str | None:
        name = self.view.author_name()
        if not name:
            self.say("Not saved: type your name in Author first.", error=True)
            return None
        return name

    def add_terrain(self) -> None:
        """Label the segment with the terrain typed into "New terrain", adding it to the
        store's taxonomy first when it is new; a name the taxonomy cannot take is refused
        with the taxonomy's own message."""
        name = self.new_terrain.value.strip()
        with self.view.lock:
            if not name:
                self.say("Not saved: type a terrain name into New terrain first.", error=True)
                return
            if self.author() is None or self.view.current is None:
                return
            try:
                added = self.app.add_terrain(name)
            except TerrainlogError as exc:
                self.say(f"Not saved: {exc}", error=True)
                return
            self.label(name)
            if added and self.status.content.startswith("Saved"):
                self.say(
                    f"{self.status.content} · {name} added to the taxonomy as unclassified "
                    f"(`terrainlog labels taxonomy add {name} --class CLASS` gives it a class)"
                )

    def terrains_changed(self) -> None:
        """The taxonomy grew: the Other terrain dropdown lists every terrain."""
        self.other.options = tuple(self.app.terrains)

    def label(self, terrain: str) -> None:
        view = self.view
        with view.lock:
            if view.spans_panel.label(terrain) or view.review_panel.settle(terrain):
                return  # a span selected, or reviewer mode: theirs (panels/spans.py, review.py)
            author = self.author()
            if author is None or view.current is None:
                return
            run = self.app.queue.following(view.current, int(self.run_length.value))
            attributes = (
                {k: float(h.value) for k, h in self.attribute_inputs.items()}
                if self.attach.value
                else None
            )
            saved = self.act(
                lambda: self.app.session.label(
                    run, terrain, author, attributes=attributes, note=self.note.value.strip()
                )
            )
            if saved and self.advance.value:  # a refused label stays on its segment
                view.segment_panel.advance_past(run[-1])

    def undo(self) -> None:
        """Undo the author's own last action (never another author's)."""
        with self.view.lock:
            author = self.author()
            if author is None:
                return
            mine = [a for a in self.history if a.author == author]
            if not mine:
                reading = author in self._read_for and self.rebuilt < len(self._read_for)
                self.say(
                    f"Nothing of {author}'s to undo"
                    + (" yet: reading your earlier actions from the store…" if reading else ".")
                )
                return
            last = mine[-1]
            if last.kind == "span":  # a span is undone as one (panels/spans.py)
                self.view.spans_panel.undo(last, author)
                return
            holder: list[Action] = []

            def undo() -> Action:
                holder.append(self.app.session.undo(last, author))
                return holder[0]

            if not self.act(undo, undo=last):
                return
            done = holder[0]
            self.say(undone_text(last, done))
            if last.segment_ids and last.segment_ids[0] in self.app.queue:
                self.view.show(last.segment_ids[0])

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
        view = self.view
        with view.lock:
            author = self.author()
            if author is None or view.current is None:
                return
            if self.app.queue.row(view.current).kind != "contact":
                self.say("Accept and reject apply to contact segments.", error=True)
                return
            segment = view.current
            session = self.app.session
            if verdict == "accept":
                proposed, _origin = self.proposal(segment)
                done = self.act(lambda: session.accept(segment, author, proposed))
            else:
                done = self.act(lambda: session.reject(segment, author))
            if done and self.advance.value:  # a refused action stays on its segment
                view.segment_panel.advance_past(segment)

    # ---------------------------------------------------------------- contact boundaries
    def _on_nudge(self, edge: int, way: int) -> Callable[[Any], None]:
        return lambda _event: self.nudge(edge, way)

    def nudge(self, edge: int, way: int) -> None:
        """Move the start (edge 0) or end (edge 1) of the boundaries by NUDGE_S seconds."""
        view = self.view
        with view.lock:
            if view.current is None or self.app.queue.row(view.current).kind != "contact":
                return
            rate = self.app.views.log(self.app.queue.row(view.current).log_id).rate_hz
            step, sample = max(NUDGE_S, 1 / rate), 1 / rate
            low, high = (float(v) for v in self.bounds.value)
            if edge == 0:
                low = min(max(low + way * step, self.bounds.min), high - sample)
            else:
                high = max(min(high + way * step, self.bounds.max), low + sample)
            self.bounds.value = (low, high)

    def _brushed(self) -> None:
        """A drag across a plot (reported by the page as GEN|LOW|HIGH, in plot time) sets
        the boundaries of the contact shown."""
        view = self.view
        parts = self.brush.value.split("|")
        with view.lock:
            if len(parts) != 3 or parts[0] != view.gen or view.current is None:
                return
            if self.app.queue.row(view.current).kind != "contact":
                return
            offset = view.signals_panel.offset
            try:
                low, high = float(parts[1]) - offset, float(parts[2]) - offset
            except ValueError:
                return
            low, high = max(low, self.bounds.min), min(high, self.bounds.max)
            if high > low:
                self.bounds.value = (low, high)

    def _bounds_moved(self) -> None:
        if self._setting_bounds:
            return
        with self.view.lock:
            self._show_bounds()
            self._shade()

    def _shade(self) -> None:
        """The shading of every plot follows the boundaries: a new span in the sync element
        (the page redraws the charts; no plot data is sent)."""
        signals = self.view.signals_panel
        low, high = (float(v) + signals.offset for v in self.bounds.value)
        signals.span = (low, high)
        self.view.resync()

    def _show_bounds(self) -> None:
        current = self.view.current
        if current is None:
            return
        row = self.app.queue.row(current)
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

    def update_bounds(self, row: SegmentRow) -> None:
        """The contact folders for `row`: shown for a contact only, its boundaries and what
        Accept confirms."""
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
            self.bounds.value = (row.start_index / rate, row.end_index / rate)
        finally:
            self._setting_bounds = False
        self._show_bounds()
        proposed, origin = self.proposal(row.segment_id)
        self.proposal_info.content = (
            f"Accept [A] confirms **{proposed}** ({origin})"
            if proposed
            else "No label to accept yet: press a terrain key first"
        )

    def save_bounds(self) -> None:
        view = self.view
        with view.lock:
            author = self.author()
            if author is None or view.current is None:
                return
            row = self.app.queue.row(view.current)
            if row.kind != "contact":
                self.say("Boundaries apply to contact segments.", error=True)
                return
            log = self.app.views.log(row.log_id)
            low, high = self.bounds.value
            start = round(float(low) * log.rate_hz)
            end = round(float(high) * log.rate_hz)
            holder: dict[str, SegmentRow] = {}
            proposed, _origin = self.proposal(row.segment_id)  # kept: no second A

            def correct() -> Action:
                action, new = self.app.session.correct(
                    row.segment_id, start, end, author, label=proposed
                )
                holder["new"] = new
                return action

            self.act(correct)
            if "new" in holder:
                ids = view.queue_panel.ids
                ids.insert(ids.index(row.segment_id) + 1, holder["new"].segment_id)
                view.show(holder["new"].segment_id)

    # ---------------------------------------------------------------- saving
    def act(self, action: Callable[[], Action], undo: Action | None = None) -> bool:
        """Run `action` (the undo of `undo`, an action of the history); True when it was
        saved (the status line says which it was)."""
        self.say("Saving…")
        try:
            done = action()
        except TerrainlogError as exc:
            self.say(f"Not saved: {exc}", error=True)
            return False
        except Exception as exc:  # the store failed: say so, never pretend
            self.say(f"Not saved: {type(exc).__name__}: {exc}", error=True)
            return False
        if undo is not None:
            with contextlib.suppress(ValueError):
                self.history.remove(undo)
            self._undone.update(undo.event_ids)
        else:
            self.history.append(done)
        segments = self.view.segment_panel
        if segments.claimed in done.segment_ids:  # its claim lingers until others read this
            segments.claim_labelled_at = done.time.timestamp()
        stamp = done.time.astimezone().strftime("%H:%M:%S")
        self.say(f"Saved: {done.summary()} at {stamp} ({stored(len(done.event_ids))})")
        self.view.saved()
        return True

    def recall(self) -> None:
        """Once the page knows its author: that author's earlier actions are read from the
        store (once per author, on a background thread) into the undo history, and a page
        that did nothing yet says what its author saved last (before a restart of the
        server, or on another page)."""
        author = self.view.author_name()
        if not author:
            return
        if author not in self._read_for:
            self._read_for.add(author)
            self.app.background.submit(self._read_history, author)
        self._show_last(author)

    def _read_history(self, author: str) -> None:
        """`author`'s actions still to undo, read from the store (off the page's lock), put
        before this page's own in the history."""
        try:
            earlier = self.app.session.recent_actions(author)
        except Exception as exc:  # a table mid-commit: undo keeps this page's own actions
            with self.view.lock:
                self.rebuilt += 1
                if not self._own_status:
                    self.say(f"Could not read {author}'s earlier actions: {exc}", True, own=False)
            return
        with self.view.lock:
            known = {e for a in self.history for e in a.event_ids} | self._undone
            new = [a for a in earlier if a.event_ids and not known.intersection(a.event_ids)]
            self.history[:0] = new
            self.history.sort(key=lambda a: a.time)
            for action in new:
                if action.span_id:
                    self.view.spans_panel.span_of[action] = action.span_id
            self.rebuilt += 1
            self._show_last(author)

    def _show_last(self, author: str) -> None:
        """What `author` saved last, on a page that did nothing yet: their last action to
        undo (once read), else their last label event the queue knows."""
        if self._own_status or author != self.view.author_name():
            return
        seen = (author, self.rebuilt, len(self.history), self.app.queue.labels_version)
        if seen == self._last_shown:  # said already: each acknowledgement asks again
            return
        self._last_shown = seen
        mine = [a for a in self.history if a.author == author]
        if mine:
            last = mine[-1]
            stamp = last.time.astimezone().strftime("%Y-%m-%d %H:%M:%S")
            more = f" ({len(mine)} of your actions to undo)" if len(mine) > 1 else ""
            self.say(
                f"Last saved by {author}: {described(last)} at {stamp} · U undoes it{more}",
                own=False,
            )
            return
        said = self.app.queue.last_said(author)
        if said is None:
            self.say(NOTHING_YET, own=False)
            return
        segment, label, at = said
        stamp = datetime.fromtimestamp(at).astimezone().strftime("%Y-%m-%d %H:%M:%S")
        what = f"labelled **{label}**" if label else "cleared the label of"
        self.say(f"Last saved by {author}: {what} `{segment}` at {stamp}", own=False)

    def say(self, text: str, error: bool = False, own: bool = True) -> None:
        """The status line says `text`; `own`: something this page did or was refused
        (what the author saved before never replaces it then)."""
        self._own_status = self._own_status or own
        content = text + (" ⚠" if error else "")
        if self.status.content != content:  # the same line again sends nothing
            self.status.content = content


def described(action: Action) -> str:
    """What `action` did, in the words of the status line."""
    labels = sorted({str(label) if label else "cleared" for label in action.labels})
    shown = ", ".join(f"**{label}**" for label in labels)
    count = len(action.segment_ids)
    first = f"`{action.segment_ids[0]}`" if action.segment_ids else ""
    where = first if count == 1 else f"{count} segments ({first} …)"
    return {
        "review": f"settled {where} → {shown} (a review)",
        "span": f"labelled a span {shown}: {where}",
        "accept": f"accepted {where} as {shown}",
        "reject": f"rejected {where}",
        "correct": f"corrected the boundaries of {where}",
    }.get(action.kind, f"labelled {shown} {where}")


def undone_text(action: Action, done: Action) -> str:
    """The status line after undoing `action` (`done`: the undo): what was undone, what
    came back, and what others relabelled since kept."""
    stamp = datetime.now().astimezone().strftime("%H:%M:%S")
    when = action.time.astimezone().strftime("%H:%M:%S")
    kept = len(done.kept)
    who = ", ".join(sorted({a for a in done.kept_by if a})) or "someone"
    kept_text = (
        f"; {kept} segment{'s' if kept != 1 else ''} relabelled since by {who} kept "
        f"{'their' if kept != 1 else 'its'} label"
        if kept
        else ""
    )
    if not done.event_ids:
        return (
            f"Nothing to undo in {described(action)} (saved {when}): relabelled since by {who}, "
            "whose labels stay · U goes further back"
        )
    back = ", ".join(sorted({str(label) if label else "unlabelled" for label in done.labels}))
    count = len(done.segment_ids)
    return (
        f"Saved: undo of {described(action)} (saved {when}): {count} segment"
        f"{'s' if count != 1 else ''} back to {back}{kept_text} at {stamp} "
        f"({stored(len(done.event_ids))})"
    )
