"""The queue panel: which segments this page goes through (order, filters), finding one
(go to, search, a click on a hit) and the progress line."""

from __future__ import annotations

import html
import time
from typing import Any

from terrainlog.label_ui.page import PICK_LABEL, parse_pick
from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import ORDERS, STATES, QueueFilter

__all__ = ["SEARCH_HITS", "QueuePanel"]

SEARCH_HITS = 12  # queue search hits listed


class QueuePanel(Panel):
    """This page's order of segments (`ids`), its filters and search, and the progress."""

    ids: list[str]
    progress: Any
    order: Any
    log_filter: Any
    source_filter: Any
    state_filter: Any
    detector_filter: Any
    goto: Any
    search: Any
    search_hits: Any
    pick: Any

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.ids = []

    def build_progress(self) -> None:
        self.progress = self.gui.add_markdown("")

    def build(self) -> None:
        gui, queue = self.gui, self.app.queue
        with gui.add_folder("Queue and filters"):
            self.order = gui.add_dropdown("Order", tuple(ORDERS), initial_value="unlabelled first")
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
            self.goto.on_update(lambda _: self.view.open_segment(self.goto.value.strip()))
            self.search = gui.add_text(
                "Search queue", initial_value="", hint="segment id prefix, label or log"
            )
            self.search.on_update(lambda _: self._search())
            self.search_hits = gui.add_html("")
            self.pick = gui.add_text(PICK_LABEL, initial_value="")
            self.pick.on_update(lambda _: self._picked())
        for handle in self.filters():
            handle.on_update(lambda _: self.reorder())

    def filters(self) -> tuple[Any, ...]:
        return (
            self.order,
            self.log_filter,
            self.source_filter,
            self.state_filter,
            self.detector_filter,
        )

    def where(self) -> QueueFilter:
        return QueueFilter(
            order=self.order.value,
            log=self.log_filter.value,
            source_label=self.source_filter.value,
            state=self.state_filter.value,
            detector=self.detector_filter.value,
        )

    def reorder(self) -> None:
        """The order or a filter changed: this page's segments anew, from the first."""
        with self.view.lock:
            self.ids = self.app.queue.ordered(self.where())
            self.view.segment_panel.move(-1, 1, stay=True)

    def segments_changed(self) -> None:
        """The queue took in the segments of a log ingested since: the filters' choices
        and this page's order anew; the page stays on the segment it shows (N goes on from
        there), or opens the first when it showed none."""
        queue, view = self.app.queue, self.view
        with view.lock:
            for handle, choices in (
                (self.log_filter, queue.log_names()),
                (self.source_filter, queue.source_labels()),
                (self.detector_filter, queue.detectors()),
            ):
                if tuple(handle.options) != ("all", *choices):
                    handle.options = ("all", *choices)
            ids = queue.ordered(self.where())
            if view.current is not None and view.current not in ids:
                ids.append(view.current)  # opened by a search or a click: N goes on from it
            self.ids = ids
            if view.current is None:
                view.segment_panel.move(-1, 1, stay=True)
            else:
                self.update_progress()

    def done_since_open(self, segment_id: str) -> bool:
        """Labelled by a person after this page opened, or cleared by a person (a rejected
        or replaced contact), in a view of the work left. A source label does not count: a
        log ingested while the page is open brings its source labels with it, and its
        segments are work like any other."""
        if self.order.value == "disagreements" or self.state_filter.value == "labelled":
            return False
        queue = self.app.queue
        return (
            queue.label_times.get(segment_id, 0.0) > self.view.opened_at
            and queue.label_origins.get(segment_id) != "source"
        ) or segment_id in queue.cleared

    # ---------------------------------------------------------------- search and picks
    def _search(self) -> None:
        """List the queue's segments matching the search (this view's order first)."""
        query = self.search.value.strip()
        with self.view.lock:
            hits = self.app.queue.search(query, first=self.ids) if query else []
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
            self.view.open_segment(fields[0])
            return
        if what != "strip":
            return
        try:
            at_s, tolerance_s = float(fields[0]), abs(float(fields[1]))
        except ValueError:
            return
        with self.view.lock:
            target = self.view.segment_panel.segment_at(at_s, tolerance_s)
            if target is not None:
                self.view.open_segment(target)

    # ---------------------------------------------------------------- progress
    def update_progress(self) -> None:
        queue = self.app.queue
        labelled, total, counts = queue.progress()
        reviewed = queue.reviewed()
        per = ", ".join(f"{label} {n}" for label, n in counts) or "none yet"
        self.progress.content = (
            f"reviewed by people: {reviewed} of {total} ({100 * reviewed / max(total, 1):.1f}%)"
            f"  \n{labelled} of {total} labelled (source and people)  \n"
            f"{per}  \nthis view: {len(self.ids)} segments{self._pace(total - reviewed)}"
        )

    def _pace(self, left: int) -> str:
        """This page's labelling rate over its last ten minutes, and the time left at it."""
        now = time.time()
        history = self.view.labelling_panel.history
        recent = [a for a in history if now - a.time.timestamp() < 600]
        if len(recent) < 2:
            return ""
        span_min = max((now - recent[0].time.timestamp()) / 60, 1 / 60)
        rate = sum(len(a.segment_ids) for a in recent) / span_min
        return f"  \nyou: {rate:.1f} segments/min · about {left / rate:.0f} min left at that pace"
