"""The spans panel: a time span selected by a drag, and a terrain key that labels every
segment inside it (`terrainlog.labels.spans.label_span`) as one undoable action.

The selection is made in the page: a drag across the whole-log strip, or a drag with Shift
held across a plot (a plain drag there still zooms, or sets a contact's boundaries). The
page script of this module (`span_script_html`, sent once per page in an element of its own,
a constant of this module carrying no user text) reports the drag as
`GEN|WHERE|LOW|HIGH|COUNT` through the hidden input `SPAN_LABEL` (WHERE: `strip`, seconds
since the log's first sample, or `plot`, plot seconds; `clear` for Escape), over the same
token-guarded connection as every other message. Until the server answers (a new
generation of the sync element, see page.py) the page holds the UI's keys back, so a
terrain key pressed right after the drag acts on the span, never on the segment alone.

The server keeps the selection (`selection`: log, start and end in seconds since the log's
first sample) and the page draws it from the element `tl-span` (`data-sel`, and
`data-offset`, plot seconds minus log seconds, for the plots) as a shaded band over the
strip and every plot. With a span selected, a terrain key (or button) labels every segment
of the shown segment's kind that the span covers by at least `MIN_OVERLAP` of its samples,
each with the covered share as its confidence: one store transaction, one entry of the
page's undo history; U writes the span's undo (`undo_span`). Escape clears the selection,
and so does opening a segment of another log.
"""

from __future__ import annotations

import html
import json
import math
from datetime import datetime
from typing import Any

from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import SegmentRow
from terrainlog.label_ui.session import Action, SessionError
from terrainlog.labels.spans import MIN_OVERLAP, label_span, undo_span

__all__ = ["SPAN_LABEL", "SpansPanel", "parse_span", "span_script_html"]

SPAN_LABEL = "tlspan"  # the hidden input the page reports a selected span through
DRAG_PX = 4  # a drag shorter than this is a click (a click on the strip opens a segment)
NO_SPAN = (
    "No span selected: drag across the whole-log strip (or Shift+drag across a plot), then "
    "press a terrain key to label every segment inside it."
)

# One line once sent (newlines become spaces): no `//` comments in it.
_SCRIPT = r"""
(function () {
  if (window.__tlSpan) return;
  var sp = window.__tlSpan = {sent: 0, drag: null, swallow: false, shown: ""};
  function sync() { return document.getElementById("tl-sync"); }
  function mine() { return document.getElementById("tl-span"); }
  function rowOf(label) {
    var labels = document.querySelectorAll("label");
    for (var i = 0; i < labels.length; i++) {
      if (labels[i].textContent.trim() !== label) continue;
      for (var a = labels[i].parentElement; a; a = a.parentElement) {
        if (a.querySelector("input")) return a;
      }
    }
    return null;
  }
  function setInput(input, value) {
    var setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    setter.call(input, value);
    input.dispatchEvent(new Event("input", {bubbles: true}));
  }
  function charts() {
    var s = sync(), reg = (window.__viserTestpoints || {}).uplots || {}, out = [];
    if (!s) return out;
    var strip = reg[s.dataset.strip || ""];
    if (strip && strip.chart) out.push({u: strip.chart, where: "strip"});
    (s.dataset.plots || "").split(",").filter(Boolean).forEach(function (id) {
      if (reg[id] && reg[id].chart) out.push({u: reg[id].chart, where: "plot"});
    });
    return out;
  }
  function chartAt(target) {
    var all = charts();
    for (var i = 0; i < all.length; i++) {
      if (target && all[i].u.over.contains(target)) return all[i];
    }
    return null;
  }
  function send(where, lo, hi) {
    var row = rowOf("SPAN_LABEL");
    var input = row ? row.querySelector("input") : null;
    if (!input) return;
    var tl = window.__tl || {};
    sp.sent += 1;
    setInput(input, [tl.gen || "", where, lo, hi, sp.sent].join("|"));
    if (window.__tl) window.__tl.pending = true;
  }
  document.addEventListener("mousedown", function (e) {
    sp.swallow = false;
    if (e.button !== 0) return;
    var hit = chartAt(e.target);
    if (!hit || (hit.where === "plot" && !e.shiftKey)) return;
    if (hit.where === "plot") { e.stopPropagation(); e.preventDefault(); }
    var x = e.clientX - hit.u.over.getBoundingClientRect().left;
    sp.drag = {hit: hit, x0: x, x1: x, moved: false};
  }, true);
  window.addEventListener("mousemove", function (e) {
    var d = sp.drag;
    if (!d) return;
    var r = d.hit.u.over.getBoundingClientRect();
    d.x1 = Math.min(Math.max(e.clientX - r.left, 0), r.width);
    if (Math.abs(d.x1 - d.x0) >= DRAG_PX) d.moved = true;
  }, true);
  window.addEventListener("mouseup", function () {
    var d = sp.drag;
    sp.drag = null;
    if (!d || !d.moved) return;
    sp.swallow = true;
    var u = d.hit.u;
    var lo = u.posToVal(Math.min(d.x0, d.x1), "x"), hi = u.posToVal(Math.max(d.x0, d.x1), "x");
    send(d.hit.where, lo, hi);
  }, true);
  document.addEventListener("click", function (e) {
    if (!sp.swallow) return;
    sp.swallow = false;
    if (chartAt(e.target)) { e.stopPropagation(); e.preventDefault(); }
  }, true);
  window.addEventListener("keydown", function (e) {
    if (e.key !== "Escape") return;
    var t = e.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.isContentEditable)) return;
    var s = mine();
    if (!sp.drag && s && s.dataset.sel) send("clear", 0, 0);
    sp.drag = null;
  }, true);
  function band(u) {
    var box = u.over.querySelector(".tl-span-sel");
    if (!box) {
      box = document.createElement("div");
      box.className = "tl-span-sel";
      box.style.cssText = "position:absolute;top:0;bottom:0;display:none;pointer-events:none;" +
        "background:rgba(255,152,0,0.22);border-left:2px solid #e65100;" +
        "border-right:2px solid #e65100;box-sizing:border-box;z-index:1";
      u.over.appendChild(box);
    }
    return box;
  }
  function place(box, lo, hi, width) {
    box.style.borderLeftWidth = lo >= 0 ? "2px" : "0";
    box.style.borderRightWidth = hi <= width ? "2px" : "0";
    lo = Math.max(lo, 0); hi = Math.min(hi, width);
    if (!(hi - lo >= 1)) { if (box.style.display !== "none") box.style.display = "none"; return 0; }
    box.style.display = "block";
    box.style.left = lo + "px";
    box.style.width = (hi - lo) + "px";
    return hi - lo;
  }
  function paint() {
    var s = mine(), d = sp.drag;
    var sel = ((s && s.dataset.sel) || "").split("|");
    var offset = parseFloat((s && s.dataset.offset) || "0") || 0;
    var drawn = [];
    charts().forEach(function (c) {
      var u = c.u, box = band(u), width = u.over.clientWidth;
      if (d && d.moved && d.hit.u === u) {
        place(box, Math.min(d.x0, d.x1), Math.max(d.x0, d.x1), width);
        return;
      }
      if (sel.length !== 2) { place(box, 0, 0, width); return; }
      var shift = c.where === "plot" ? offset : 0;
      var px = place(box, u.valToPos(parseFloat(sel[0]) + shift, "x"),
        u.valToPos(parseFloat(sel[1]) + shift, "x"), width);
      if (px > 0) drawn.push(c.where);
    });
    sp.shown = sel.length === 2 ? sel.join("|") + "@" + drawn.join(",") : "";
    var row = rowOf("SPAN_LABEL");
    if (row && row.style.display !== "none") row.style.display = "none";
    requestAnimationFrame(paint);
  }
  requestAnimationFrame(paint);
})();
"""


def span_script_html() -> str:
    """The element that runs this panel's page script once."""
    code = (
        _SCRIPT.replace("SPAN_LABEL", SPAN_LABEL)
        .replace("DRAG_PX", str(DRAG_PX))
        .replace("\n", " ")
    )
    script = html.escape(code, quote=True)
    return f'<img src="data:," alt="" style="display:none" onerror="{script}">'


def parse_span(value: str) -> tuple[str, str, float, float] | None:
    """(generation, where, low, high) from the span input (`GEN|WHERE|LOW|HIGH|COUNT`;
    where: strip, plot or clear); None for anything else."""
    parts = value.split("|")
    if len(parts) != 5 or parts[1] not in ("strip", "plot", "clear"):
        return None
    try:
        low, high = float(parts[2]), float(parts[3])
    except ValueError:
        return None
    if not (math.isfinite(low) and math.isfinite(high)):
        return None
    return parts[0], parts[1], low, high


class SpansPanel(Panel):
    """The selected span (`selection`: log id, start s, end s since the log's first sample)
    and the span actions of this page's undo history (`span_of`: action -> span id)."""

    element: Any
    readout: Any
    input: Any

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.selection: tuple[str, float, float] | None = None
        self.span_of: dict[Action, str] = {}
        self._offset = 0.0

    def build(self) -> None:
        gui = self.gui
        with gui.add_folder("Span"):
            gui.add_html(span_script_html())
            self.element = gui.add_html(self._element_html())
            self.readout = gui.add_markdown(NO_SPAN)
            self.input = gui.add_text(SPAN_LABEL, initial_value="")
            self.input.on_update(lambda _: self._selected())

    # ---------------------------------------------------------------- the selection
    def _element_html(self) -> str:
        sel = "" if self.selection is None else f"{self.selection[1]!r}|{self.selection[2]!r}"
        return (
            f'<div id="tl-span" data-sel="{html.escape(sel)}" '
            f'data-offset="{json.dumps(float(self._offset))}" style="display:none"></div>'
        )

    def shown(self, row: SegmentRow) -> None:
        """The view opened `row` (its plots are updated): a selection on another log goes;
        the page learns the new plots' offset."""
        offset = self.view.signals_panel.offset
        if self.selection is not None and self.selection[0] != row.log_id:
            self.selection = None
            self._show()
        elif offset != self._offset:
            self._offset = offset
            self.element.content = self._element_html()

    def clear(self) -> None:
        if self.selection is not None:
            self.selection = None
            self._show()

    def _selected(self) -> None:
        """The page reported a drag (or Escape); the page gets a new generation whatever
        came, which lets its keys go again."""
        view = self.view
        parsed = parse_span(self.input.value)
        with view.lock:
            try:
                if parsed is None:
                    return
                gen, where, low, high = parsed
                if where == "clear":
                    self.clear()
                    return
                if gen != view.gen or view.current is None:
                    return  # drawn for what the page showed before: dropped
                row = self.app.queue.row(view.current)
                log = self.app.views.log(row.log_id)
                if where == "plot":
                    low, high = low - view.signals_panel.offset, high - view.signals_panel.offset
                duration = log.sample_count / log.rate_hz
                low, high = max(min(low, high), 0.0), min(max(low, high), duration)
                if high - low < 1.0 / log.rate_hz:
                    return
                self.selection = (row.log_id, low, high)
                self._show()
            finally:
                view.publish()

    def inside(self, kind: str) -> list[tuple[SegmentRow, float]]:
        """The queue's segments of `kind` that the selection covers by at least
        `MIN_OVERLAP` of their samples, with the share covered, in time order."""
        if self.selection is None:
            return []
        log_id, low, high = self.selection
        rate = self.app.views.log(log_id).rate_hz
        start, end = round(low * rate), round(high * rate)
        found = []
        for row in self.app.queue.of_log(log_id):
            covered = min(end, row.end_index) - max(start, row.start_index)
            share = covered / row.samples if row.samples > 0 else 0.0
            if row.kind == kind and share >= MIN_OVERLAP - 1e-12:
                found.append((row, share))
        return sorted(found, key=lambda f: (f[0].start_index, f[0].member, f[0].segment_id))

    def _kind(self) -> str | None:
        current = self.view.current
        return None if current is None else self.app.queue.row(current).kind

    def _show(self) -> None:
        self.element.content = self._element_html()
        if self.selection is None:
            self.readout.content = NO_SPAN
            return
        log_id, low, high = self.selection
        kind = self._kind() or "?"
        count = len(self.inside(kind))
        name = next((r.log_name for r in self.app.queue.of_log(log_id)), log_id)
        self.readout.content = (
            f"**Span {low:.2f} to {high:.2f} s** of {html.escape(name)} ({high - low:.2f} s): "
            f"{count} {kind} segment{'s' if count != 1 else ''} inside it "
            f"(at least {MIN_OVERLAP:.0%} covered). A terrain key labels them all · "
            "Esc clears the span."
        )

    # ---------------------------------------------------------------- labelling
    def label(self, terrain: str) -> bool:
        """With a span selected: label every segment of the shown kind inside it with
        `terrain` (one action of this page's undo history); True when the key was the
        span's (it was selected), whether or not it saved."""
        view = self.view
        labelling = view.labelling_panel
        with view.lock:
            if self.selection is None:
                return False
            kind = self._kind()
            if kind is None or self.selection[0] != self.app.queue.row(str(view.current)).log_id:
                self.clear()
                return False
            author = labelling.author()
            if author is None:
                return True
            log_id, low, high = self.selection
            if not self.inside(kind):
                labelling.say(
                    f"Not saved: the span {low:.2f} to {high:.2f} s covers no {kind} segment "
                    f"by {MIN_OVERLAP:.0%} or more; drag a longer one.",
                    error=True,
                )
                return True
            shares: list[float] = []

            def commit() -> Action:
                session = self.app.session
                done = label_span(
                    session.store,
                    log_id,
                    low,
                    high,
                    terrain,
                    author,
                    kind,
                    maintain=session.maintain,
                )
                self.app.session.refresh()  # the queue holds the span's labels now
                action = Action(
                    kind="span",
                    author=author,
                    event_ids=done.event_ids,
                    segment_ids=done.segment_ids,
                    labels=done.labels,
                    before=done.before,
                    time=done.span.time,
                    span_id=done.span.span_id,
                )
                self.span_of[action] = done.span.span_id
                shares.extend(done.overlaps)
                return action

            if labelling.act(commit):
                self.selection = None
                self._show()
                count = len(shares)
                stamp = labelling.history[-1].time.astimezone().strftime("%H:%M:%S")
                labelling.say(
                    f"Saved: span {low:.2f} to {high:.2f} s → {terrain}: {count} {kind} "
                    f"segment{'s' if count != 1 else ''} got the label (covered "
                    f"{min(shares):.0%} to {max(shares):.0%}) at {stamp} · U undoes the span"
                )
            return True

    def undo(self, action: Action, author: str) -> None:
        """Undo the span of `action` (the page's last action) with `undo_span`: one action;
        segments relabelled since keep their label."""
        labelling = self.view.labelling_panel
        span_id = action.span_id or self.span_of.get(action)
        kept: list[str] = []

        def commit() -> Action:
            if span_id is None:
                raise SessionError("not a span of this page: undo it with `labels span-undo`")
            session = self.app.session
            done = undo_span(session.store, span_id, author, maintain=session.maintain)
            self.app.session.refresh()  # the queue holds the labels put back
            kept.extend(done.kept)
            return Action(
                kind="undo",
                author=author,
                event_ids=done.event_ids,
                segment_ids=done.segment_ids,
                labels=done.labels,
                before=done.before,
                time=done.span.time,
            )

        with self.view.lock:
            if labelling.act(commit, undo=action):
                self.span_of.pop(action, None)
                back = len(action.segment_ids) - len(kept)
                stamp = datetime.now().astimezone().strftime("%H:%M:%S")
                relabelled = f"; {len(kept)} relabelled since kept theirs" if kept else ""
                labelling.say(
                    f"Saved: undo of the span: {back} segment{'s' if back != 1 else ''} put "
                    f"back as before it{relabelled} at {stamp}"
                )
