"""The page side of the labelling UI: keys that act only on a segment whose plots are drawn.

viser 1.1.1 sends hotkeys to the server as they come, auto-repeat included, and has no way
to say when a plot is drawn. The UI adds a small script to the page (`script_html`, sent
once per page in an `add_html` element of its own: the page is served by this server, the
script is a constant of this module and carries no user text; the sync element it reads,
`sync_html`, carries data only, so each switch sends a few hundred bytes) that:

- drops auto-repeated key presses (`KeyboardEvent.repeat`) before viser sees them;
- reads the sync element's `data-gen` (a new value each time the server shows a segment or
  answers a key), `data-x0` (the first time of the new plots' data) and `data-plots` (their
  ids), waits until every one of those uPlot charts holds data starting at `data-x0` and a
  frame has been painted, and then writes `GEN|AUTHOR|PREVIOUS` into the hidden sync input
  (PREVIOUS: the segment it drew before, so that a page reconnecting to a restarted server
  is sent back to the segment it showed);
- while a key's answer or a switch's plots are pending, drops the UI's hotkeys and counts
  them, and the sync element shows "drawing… N keys ignored";
- hooks each plot's drag selection: for a contact it reports the region (the boundaries)
  through the hidden brush input, otherwise it zooms every plot to it (double-click: back);
  the plots share one crosshair through uPlot's cursor sync (`CURSOR_SYNC`, set by the
  server in each plot's options);
- draws, under every plot's signals, the segment (`data-span`, plot seconds) as a grey
  shading with dark edges, and the model's suggestion (`data-suggest`, a colour;
  `data-conf`, its confidence) as a strip of that colour along the segment's top, as tall as
  the confidence (`BAND_SHARE` of the plot at 1): a boundary that moves or a new suggestion
  redraws the charts, no plot data is sent for either; a plot counts as drawn once it
  shows the current span;
- writes "no data" across a plot none of whose samples is a finite number (the server
  gives such a row an axis without values, and a flat one a small range around its value:
  `signals.y_range`);
- draws the shown segment's mark on the whole-log strip (`data-mark`, so the strip's data
  is sent once per log, not with every segment);
- reports a click on the whole-log strip (`data-strip`, the strip's plot id) as the time
  clicked and a tolerance of a few pixels, and a click on a queue search hit
  (`data-tl-segment`) as that segment, through the hidden pick input (`PICK_LABEL`);
- keeps the author in the page address (`?author=NAME`, via `history.replaceState`) and,
  after a reload or a reconnect, puts that name back into the Author field;
- styles the segment's plots as rows of one stacked plot (`ROW_CSS`: each row's title and
  legend over its top edge) and reports the window's size and the 3D path's mode
  (`PATH_MODES`, chosen by a click on a `data-tl-path` link and remembered in the browser's
  localStorage) through the hidden layout input (`LAYOUT_LABEL`), once the page has drawn
  and again whenever either changes;
- gives the keyboard focus back to the page after a dropdown choice, a checkbox or a
  button, and after Enter (or Escape) in a text or number field (which keeps it while
  typed in), so the next key labels.

The server is the authority: it acts on a hotkey only when the page's last acknowledged
generation is the one it published last (`ClientView.keys_ready`). The acknowledgement and
viser's hotkey travel on their own paths, so a key the page let through can reach the server
first: it waits for the acknowledgement (`KEY_WAIT_S`), one key at a time, and is refused
if none comes or the server shows something else meanwhile.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence

__all__ = [
    "CURSOR_SYNC",
    "LAYOUT_LABEL",
    "PATH_MODES",
    "PICK_LABEL",
    "SYNC_LABEL",
    "parse_ack",
    "parse_layout",
    "parse_pick",
    "script_html",
    "sync_html",
]

SYNC_LABEL = "tlsync"  # the hidden text input the page acknowledges through
PICK_LABEL = "tlpick"  # the hidden text input strip clicks and search hits come through
CURSOR_SYNC = "tl-signals"  # uPlot's cursor sync key shared by the segment's plots
STRIP_TOLERANCE_PX = 8  # a click on the strip this close to a segment opens it
BAND_SHARE = 0.22  # the model's strip at full confidence: this share of a plot's height
LAYOUT_LABEL = "tllayout"  # the hidden input the page reports its size and path mode through
PATH_MODES = ("collapsed", "normal", "wide")  # the 3D path's width (the page remembers it)
# The segment's plots as rows of one stacked plot: each row's title and legend drawn over
# its top edge (no height of their own), rows close together.
ROW_CSS = (
    ".tl-row{margin:0 6px 1px 6px!important}"
    ".tl-row .uplot{position:relative}"
    ".tl-row .u-title{position:absolute;top:0;left:64px;z-index:2;font-size:10px;"
    "line-height:12px;font-weight:600;background:rgba(255,255,255,0.75);padding:0 3px;"
    "pointer-events:none}"
    ".tl-row .u-legend{position:absolute;top:0;right:6px;z-index:2;font-size:10px;"
    "line-height:12px;margin:0;background:rgba(255,255,255,0.75);pointer-events:none}"
    ".tl-row .u-legend .u-series{padding:0 3px}"
    ".tl-row .u-legend .u-marker{width:8px;height:8px;margin-right:2px}"
)

# One line once sent (newlines become spaces): no `//` comments in it.
_SCRIPT = r"""
(function () {
  if (window.__tl) return;
  var tl = window.__tl = {gen: "", drawn: "", pending: false, ignored: 0, seen: 0,
    acks: 0, author: new URLSearchParams(location.search).get("author") || ""};
  function sync() { return document.getElementById("tl-sync"); }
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
  function rowInput(label) { var r = rowOf(label); return r ? r.querySelector("input") : null; }
  function setInput(input, value) {
    var setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    setter.call(input, value);
    input.dispatchEvent(new Event("input", {bubbles: true}));
  }
  function keys() { var s = sync(); return s ? (s.dataset.keys || "") : ""; }
  window.addEventListener("keydown", function (e) {
    var t = e.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "TEXTAREA" || t.isContentEditable)) return;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (e.key.length !== 1 || keys().indexOf(e.key.toLowerCase()) < 0) return;
    if (e.repeat || tl.pending || tl.drawn !== tl.gen) {
      e.stopImmediatePropagation(); e.preventDefault();
      if (!e.repeat) tl.ignored += 1;
      return;
    }
    tl.pending = true;
  }, true);
  function plotsReady(s) {
    /* every plot holds the new data, has been drawn with it and shows the current span */
    var ids = (s.dataset.plots || "").split(",").filter(Boolean);
    var x0 = parseFloat(s.dataset.x0);
    var reg = (window.__viserTestpoints || {}).uplots || {};
    for (var i = 0; i < ids.length; i++) {
      var tp = reg[ids[i]];
      if (!tp || !tp.chart || !tp.chart.data || !tp.chart.data[0]) return false;
      var xs = tp.chart.data[0];
      if (!xs.length || Math.abs(xs[0] - x0) > 1e-9 * Math.max(1, Math.abs(x0))) return false;
      if (tp.chart.__tlBandKey !== bandKey(s)) return false;
      if (tp.chart.__tlDataRef !== tp.chart.data) return false;
    }
    return true;
  }
  function keepAuthor() {
    var input = rowInput("Author");
    if (!input) return;
    if (document.activeElement === input) {
      tl.author = input.value.trim();
    } else if (tl.author && input.value !== tl.author) {
      setInput(input, tl.author);
    } else if (!tl.author && input.value.trim()) {
      tl.author = input.value.trim();
    }
    var params = new URLSearchParams(location.search);
    if ((params.get("author") || "") !== tl.author) {
      if (tl.author) params.set("author", tl.author); else params.delete("author");
      history.replaceState(null, "", location.pathname + "?" + params.toString());
    }
  }
  function show(s) {
    var state = s.querySelector(".tl-state");
    if (!state) return;
    var ready = tl.drawn === tl.gen && !tl.pending;
    var text = ready ? "\u25cf ready: keys act on this segment" : "\u25cc drawing\u2026 keys wait";
    var ignored = tl.ignored + (parseInt(s.dataset.refused || "0", 10) || 0);
    if (ignored) text += " \u00b7 " + ignored + " key" + (ignored > 1 ? "s" : "") +
      " ignored while drawing";
    if (state.textContent !== text) state.textContent = text;
    state.style.color = ready ? "#1b7a3a" : "#b35c00";
    s.dataset.ready = ready ? "1" : "0";
  }
  function charts(s) {
    var reg = (window.__viserTestpoints || {}).uplots || {};
    return (s.dataset.plots || "").split(",").filter(Boolean)
      .map(function (id) { return reg[id] && reg[id].chart; }).filter(Boolean);
  }
  function onSelect(u) {
    var sel = u.select;
    if (!sel || sel.width < 3) return;
    var lo = u.posToVal(sel.left, "x"), hi = u.posToVal(sel.left + sel.width, "x");
    u.setSelect({left: 0, top: 0, width: 0, height: 0}, false);
    var s = sync();
    if (!s) return;
    if (s.dataset.brush === "1") {
      var input = rowInput("tlbrush");
      if (input) setInput(input, tl.gen + "|" + lo + "|" + hi);
      tl.brushes = (tl.brushes || 0) + 1;
    } else {
      charts(s).forEach(function (c) { c.setScale("x", {min: lo, max: hi}); });
    }
  }
  function unzoom(s) {
    charts(s).forEach(function (c) {
      var xs = c.data[0];
      if (xs && xs.length) c.setScale("x", {min: xs[0], max: xs[xs.length - 1]});
    });
  }
  function pick(value) {
    var input = rowInput("tlpick");
    if (!input) return;
    tl.picks = (tl.picks || 0) + 1;
    setInput(input, value + "|" + tl.picks);
  }
  document.addEventListener("click", function (e) {
    var hit = e.target && e.target.closest ? e.target.closest("[data-tl-segment]") : null;
    if (!hit) return;
    e.preventDefault();
    pick("segment|" + hit.getAttribute("data-tl-segment"));
  }, true);
  function hookStrip(s) {
    var reg = (window.__viserTestpoints || {}).uplots || {};
    var tp = reg[s.dataset.strip || ""];
    if (!tp || !tp.chart || tp.chart.__tlStrip) return;
    var u = tp.chart;
    u.__tlStrip = true;
    u.over.style.cursor = "pointer";
    u.hooks.draw = (u.hooks.draw || []).concat([drawMark]);
    tl.markDrawn = null;
    u.over.addEventListener("click", function (e) {
      var x = e.clientX - u.over.getBoundingClientRect().left;
      var t = u.posToVal(x, "x");
      var tol = Math.abs(u.posToVal(x + STRIP_TOLERANCE_PX, "x") - t);
      pick("strip|" + t + "|" + tol);
    });
  }
  function drawMark(u) {
    var span = ((sync() || {dataset: {}}).dataset.mark || "").split("|");
    if (span.length !== 2) return;
    var lo = u.valToPos(parseFloat(span[0]), "x", true);
    var hi = u.valToPos(parseFloat(span[1]), "x", true);
    var least = 2 * (window.devicePixelRatio || 1);
    if (hi - lo < least) { lo = (lo + hi - least) / 2; hi = lo + least; }
    var ctx = u.ctx;
    ctx.save();
    ctx.fillStyle = "rgba(214,39,40,0.4)";
    ctx.fillRect(lo, u.bbox.top, hi - lo, u.bbox.height);
    ctx.restore();
    tl.markPx = (hi - lo) / (window.devicePixelRatio || 1);
    tl.markDrawn = span.join("|");
  }
  function redrawStrip(s) {
    var reg = (window.__viserTestpoints || {}).uplots || {};
    var tp = reg[s.dataset.strip || ""];
    if (tp && tp.chart && tl.markDrawn !== (s.dataset.mark || "")) {
      tl.markDrawn = s.dataset.mark || "";
      tp.chart.redraw(false);
    }
  }
  function bandKey(s) {
    return [s.dataset.span || "", s.dataset.suggest || "", s.dataset.conf || ""].join("|");
  }
  function noData(u) {
    if (u.__tlDataRef !== u.data) {
      u.__tlDataRef = u.data;
      var none = !!u.data && u.data.length > 1;
      for (var i = 1; none && i < u.data.length; i++) {
        var ys = u.data[i] || [];
        for (var j = 0; j < ys.length; j++) {
          if (ys[j] != null && isFinite(ys[j])) { none = false; break; }
        }
      }
      u.__tlNoData = none;
    }
  }
  function paintNoData(u) {
    if (!u.__tlNoData) return;
    var box = u.bbox, ctx = u.ctx, px = window.devicePixelRatio || 1;
    var x = box.left + box.width / 2, y = box.top + box.height / 2;
    ctx.save();
    ctx.font = (13 * px) + "px sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    var w = ctx.measureText("no data").width + 12 * px;
    ctx.fillStyle = "rgba(255,255,255,0.9)";
    ctx.fillRect(x - w / 2, y - 10 * px, w, 20 * px);
    ctx.fillStyle = "#6a6a6a";
    ctx.fillText("no data", x, y);
    ctx.restore();
  }
  function drawBands(u) {
    var s = sync();
    if (!s) return;
    noData(u);
    u.__tlBandKey = bandKey(s);
    var span = (s.dataset.span || "").split("|");
    if (span.length !== 2) return;
    var box = u.bbox, ctx = u.ctx, px = window.devicePixelRatio || 1;
    var lo = Math.max(u.valToPos(parseFloat(span[0]), "x", true), box.left);
    var hi = Math.min(u.valToPos(parseFloat(span[1]), "x", true), box.left + box.width);
    if (!(hi > lo)) return;
    ctx.save();
    ctx.fillStyle = "rgba(90,90,90,0.12)";
    ctx.fillRect(lo, box.top, hi - lo, box.height);
    ctx.fillStyle = "rgba(60,60,60,0.75)";
    ctx.fillRect(lo, box.top, px, box.height);
    ctx.fillRect(hi - px, box.top, px, box.height);
    var colour = s.dataset.suggest || "", conf = parseFloat(s.dataset.conf || "0");
    if (colour && conf > 0) {
      var h = Math.max(3 * px, BAND_SHARE * box.height * Math.min(conf, 1));
      ctx.fillStyle = colour;
      ctx.fillRect(lo, box.top, hi - lo, h);
    }
    ctx.restore();
    u.__tlBands = {lo: parseFloat(span[0]), hi: parseFloat(span[1]), colour: colour,
      conf: conf, top: box.top / px, height: h ? h / px : 0};
  }
  function redrawBands(s) {
    var key = bandKey(s);
    charts(s).forEach(function (u) { if (u.__tl && u.__tlBandKey !== key) u.redraw(false); });
  }
  function hookPlots(s) {
    charts(s).forEach(function (u) {
      if (u.__tl) return;
      u.__tl = true;
      var box = u.root.closest ? u.root.closest(".uplot-container") : null;
      if (box) box.classList.add("tl-row");
      u.hooks.setSelect = (u.hooks.setSelect || []).concat([onSelect]);
      u.over.addEventListener("dblclick", function () { unzoom(sync()); });
      u.hooks.drawClear = (u.hooks.drawClear || []).concat([drawBands]);
      u.hooks.draw = (u.hooks.draw || []).concat([paintNoData]);
      u.redraw(false);
    });
  }
  function addStyle() {
    if (document.getElementById("tl-style")) return;
    var style = document.createElement("style");
    style.id = "tl-style";
    style.textContent = ROW_CSS;
    document.head.appendChild(style);
  }
  function pathMode() {
    var mode = "";
    try { mode = localStorage.getItem("tl-path") || ""; } catch (err) { mode = ""; }
    return PATH_MODES.indexOf(mode) >= 0 ? mode : "normal";
  }
  function sendLayout(mode) {
    var input = rowInput("tllayout");
    if (!input) return false;
    tl.layouts = (tl.layouts || 0) + 1;
    tl.layout = [mode, innerWidth, innerHeight].join("|");
    setInput(input, tl.layout + "|" + tl.layouts);
    return true;
  }
  document.addEventListener("click", function (e) {
    var t = e.target;
    var path = t && t.closest ? t.closest("[data-tl-path]") : null;
    if (path) {
      e.preventDefault();
      tl.mode = path.getAttribute("data-tl-path");
      try { localStorage.setItem("tl-path", tl.mode); } catch (err) { tl.stored = false; }
      sendLayout(tl.mode);
      return;
    }
    if (t && t.closest && (t.closest("[role=option]") || t.closest("button"))) tl.release = 3;
  }, true);
  document.addEventListener("change", function (e) {
    var t = e.target;
    if (t && t.tagName === "INPUT" && /^(checkbox|radio|range)$/.test(t.type)) tl.release = 3;
  }, true);
  document.addEventListener("keydown", function (e) {
    var t = e.target;
    if (e.key === "Enter" && t && t.getAttribute && t.getAttribute("aria-haspopup")) {
      tl.release = 3;
    } else if (t && !(t.getAttribute && t.getAttribute("aria-haspopup")) &&
        ((e.key === "Enter" && t.tagName === "INPUT") ||
         (e.key === "Escape" && (t.tagName === "INPUT" || t.tagName === "TEXTAREA")))) {
      tl.typed = true; tl.release = 2;
    }
  }, true);
  function release() {
    if (!tl.release) return;
    tl.release -= 1;
    if (tl.release) return;
    var a = document.activeElement, typed = tl.typed;
    tl.typed = false;
    if (!a || a === document.body || !a.blur) return;
    var typing = a.tagName === "TEXTAREA" || (a.tagName === "INPUT" &&
      !/^(checkbox|radio|range|button)$/.test(a.type) && !a.readOnly);
    if (typing && !a.getAttribute("aria-haspopup") && !typed) return;
    if (a.getAttribute("aria-expanded") === "true") { tl.release = 1; tl.typed = typed; return; }
    a.blur();
    tl.released = (tl.released || 0) + 1;
  }
  var pendingGen = "", frames = 0;
  function tick() {
    var s = sync();
    var row = rowOf("tlsync");
    var input = row ? row.querySelector("input") : null;
    if (row && row.style.display !== "none") row.style.display = "none";
    ["tlbrush", "tlpick", "tllayout"].forEach(function (label) {
      var hidden = rowOf(label);
      if (hidden && hidden.style.display !== "none") hidden.style.display = "none";
    });
    keepAuthor();
    addStyle();
    release();
    if (!tl.mode) tl.mode = pathMode();
    var shape = [tl.mode, innerWidth, innerHeight].join("|");
    if (tl.acks > 0 && tl.layout !== shape) sendLayout(tl.mode);
    if (s) {
      hookPlots(s);
      hookStrip(s);
      redrawStrip(s);
      redrawBands(s);
      var gen = s.dataset.gen || "";
      if (gen !== tl.gen) {
        tl.gen = gen; tl.pending = false; tl.seen += 1; frames = 0; tl.genAt = performance.now();
      }
      if (tl.drawn !== tl.gen && plotsReady(s)) {
        if (pendingGen !== tl.gen) { pendingGen = tl.gen; frames = 0; }
        frames += 1;
        if (frames >= 2 && input) {
          tl.drawn = tl.gen; tl.acks += 1; tl.drawnAt = performance.now();
          setInput(input, tl.gen + "|" + tl.author + "|" + (tl.segment || ""));
          tl.segment = s.dataset.segment || "";
        }
      }
      show(s);
    }
    requestAnimationFrame(tick);
  }
  requestAnimationFrame(tick);
})();
"""


def script_html() -> str:
    """The element that runs the page script once (sent once per page, never again)."""
    code = (
        _SCRIPT.replace("STRIP_TOLERANCE_PX", str(STRIP_TOLERANCE_PX))
        .replace("ROW_CSS", json.dumps(ROW_CSS))
        .replace("PATH_MODES", json.dumps(list(PATH_MODES)))
        .replace("BAND_SHARE", repr(BAND_SHARE))
        .replace("\n", " ")
    )
    script = html.escape(code, quote=True)
    return f'<img src="data:," alt="" style="display:none" onerror="{script}">'


def sync_html(
    gen: str,
    x0: float,
    plots: Sequence[str],
    keys: str,
    segment: str,
    *,
    refused: int = 0,
    brush: bool = False,
    strip: str = "",
    mark: tuple[float, float] | None = None,
    suggest: str = "",
    span: tuple[float, float] | None = None,
    confidence: float = 0.0,
) -> str:
    """The sync element: what the page must have drawn before keys act; `refused` counts
    the keys the server ignored (they slipped past the script); with `brush`, a drag across
    a plot sets the boundaries (else it zooms every plot); `strip` is the whole-log strip's
    plot id and `mark` the span it marks (s), `suggest` the colour of the model band
    (empty: no suggestion) and `confidence` its height; `span` is the segment the plots
    shade (plot seconds)."""
    marked = "" if mark is None else f"{float(mark[0])!r}|{float(mark[1])!r}"
    shaded = "" if span is None else f"{float(span[0])!r}|{float(span[1])!r}"
    return (
        f'<div id="tl-sync" data-gen="{html.escape(gen)}" data-x0="{json.dumps(float(x0))}" '
        f'data-plots="{html.escape(",".join(plots))}" data-keys="{html.escape(keys)}" '
        f'data-segment="{html.escape(segment)}" data-refused="{int(refused)}" '
        f'data-brush="{int(brush)}" data-strip="{html.escape(strip)}" '
        f'data-suggest="{html.escape(suggest)}" data-mark="{marked}" '
        f'data-span="{shaded}" data-conf="{float(confidence)!r}" '
        'style="font-size:0.85em;padding:2px 0">'
        '<span class="tl-state">…</span></div>'
    )


def parse_pick(value: str) -> tuple[str, list[str]]:
    """(what, its fields) from the pick input: ("segment", [ID]) for a search hit,
    ("strip", [TIME_S, TOLERANCE_S]) for a click on the whole-log strip; the page's
    trailing click counter is dropped. ("", []) for anything else."""
    parts = value.split("|")
    if len(parts) == 3 and parts[0] == "segment":
        return "segment", [parts[1]]
    if len(parts) == 4 and parts[0] == "strip":
        return "strip", parts[1:3]
    return "", []


def parse_layout(value: str) -> tuple[str, int, int] | None:
    """(path mode, window width, window height) from the layout input (`MODE|W|H|COUNT`);
    None for anything else."""
    parts = value.split("|")
    if len(parts) != 4 or parts[0] not in PATH_MODES:
        return None
    try:
        width, height = int(float(parts[1])), int(float(parts[2]))
    except ValueError:
        return None
    return (parts[0], width, height) if width > 0 and height > 0 else None


def parse_ack(value: str) -> tuple[str, str, str]:
    """(generation, author, previously drawn segment) from what the page wrote into the sync
    input."""
    parts = value.split("|", 2)
    while len(parts) < 3:
        parts.append("")
    return parts[0], parts[1].strip(), parts[2].strip()
