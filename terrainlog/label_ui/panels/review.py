"""The review panel: a reviewer mode that lists the disagreements (who labelled what, and
when), settles the shown one with a terrain key, and shows how far each pair of authors
agrees (counts and Cohen's kappa).

Everything comes from the label events (`terrainlog.labels.agreement`): `disagreements`
for the open ones, `agreement_report` for the figures, the same ones
`terrainlog labels agreement --json` prints. With reviewer mode on, a terrain key (or button)
settles the shown segment: one event of origin `review` by the page's author (`settle`),
and the page moves on to the next open disagreement when *Label and next* is ticked; a
settled segment is changed by settling it again (the latest review counts). Settling is an
action of the page's undo history like a label: U takes the review back (an event
`undo of <event id>`, origin `review`, that puts back the label from before it), and the
disagreement is open again. A span selected (panels/spans.py) still takes the key first.

The figures are computed from the whole labels table, so only in reviewer mode, and off the
page's lock: on the server's background threads (the last request's result is the one
shown), again whenever the labels change (this page's or anyone's).
"""

from __future__ import annotations

import html
from datetime import datetime
from typing import Any

from terrainlog.label_ui.panels.base import Panel
from terrainlog.labels.agreement import (
    AgreementReport,
    Disagreement,
    agreement_report,
    disagreements,
)
from terrainlog.labels.events import read_events

__all__ = ["LISTED", "ReviewPanel"]

LISTED = 12  # disagreements listed (the rest are counted)
SETTLED_NOTE = "settled in the label UI"
OFF = "Reviewer mode is off: tick it to list disagreements and settle them with a terrain key."


def _when(time: datetime) -> str:
    return time.astimezone().strftime("%m-%d %H:%M:%S")


def _said(item: Disagreement) -> str:
    """Every author's label and time, oldest first (settled ones struck through)."""
    parts = []
    for said in item.labels:
        text = (
            f"<b>{html.escape(said.author)}</b> {html.escape(said.label or 'cleared')} "
            f"<span style='color:#777'>{_when(said.time)}</span>"
        )
        parts.append(f"<s>{text}</s>" if said.settled else text)
    if item.review is not None:
        parts.append(
            f"review by <b>{html.escape(item.review.author)}</b> "
            f"{html.escape(item.review.label or 'cleared')} "
            f"<span style='color:#777'>{_when(item.review.time)}</span>"
        )
    return " · ".join(parts)


def _figure(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


class ReviewPanel(Panel):
    """Reviewer mode (`active`), the open disagreements (`open`) and the agreement figures
    (`report`), as last computed."""

    toggle: Any
    readout: Any
    pairs_html: Any
    list_html: Any

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.active = False
        self.open: list[Disagreement] = []
        self.report: AgreementReport | None = None
        self.computed = 0  # how many results were shown (tests wait on it)
        self._asked = 0
        self._shown = 0

    def build(self) -> None:
        gui = self.gui
        with gui.add_folder("Review"):
            self.toggle = gui.add_checkbox("Reviewer mode", initial_value=False)
            self.toggle.on_update(lambda _: self._toggled())
            self.readout = gui.add_html(f"<div style='font-size:0.85em'>{OFF}</div>")
            self.pairs_html = gui.add_html("")
            self.list_html = gui.add_html("")

    # ---------------------------------------------------------------- what the view calls
    def labels_changed(self) -> None:
        """Labels changed (here or elsewhere): the figures and the list anew, in reviewer
        mode."""
        if self.active:
            self.refresh()

    def refresh(self) -> None:
        """Compute the figures on a background thread; the newest request's result shows."""
        self._asked += 1
        self.app.background.submit(self._compute, self._asked)

    def _toggled(self) -> None:
        with self.view.lock:
            self.active = bool(self.toggle.value)
            if self.active:
                self.readout.content = "<div style='font-size:0.85em'>Reading the labels…</div>"
                self.refresh()
            else:
                self.readout.content = f"<div style='font-size:0.85em'>{OFF}</div>"
                self.report, self.open = None, []
                self.pairs_html.content = ""
                self.list_html.content = ""

    def _compute(self, ticket: int) -> None:
        try:
            events = read_events(self.app.session.store)
            report, found = agreement_report(events), disagreements(events)
        except Exception as exc:  # a table mid-commit: the next change reads it again
            with self.view.lock:
                self.readout.content = html.escape(f"Could not read the labels: {exc}")
            return
        with self.view.lock:
            if ticket <= self._shown or not self.active:
                return  # a newer result is shown already
            self._shown = ticket
            first = self.report is None
            self.report, self.open = report, found
            self.computed += 1
            self._draw()
            current = self.view.current
            if first and found and all(d.segment_id != current for d in found):
                self._open_next(None)  # reviewer mode on: the first disagreement

    # ---------------------------------------------------------------- drawing
    def _draw(self) -> None:
        report = self.report
        if report is None:
            return
        self.readout.content = self._readout_html()
        rows = "".join(
            f'<tr class="tl-pair" data-pair="{html.escape(p.author_a)}|'
            f'{html.escape(p.author_b)}" data-kappa="{"" if p.kappa is None else repr(p.kappa)}"'
            f' data-segments="{p.segments}" data-agree="{p.agree}">'
            f"<td>{html.escape(p.author_a)} / {html.escape(p.author_b)}</td>"
            f"<td align=right>{p.segments}</td><td align=right>{p.agree}</td>"
            f"<td align=right>{_figure(p.observed)}</td>"
            f'<td align=right class="tl-kappa">{_figure(p.kappa)}</td></tr>'
            for p in report.pairs
        )
        authors = " · ".join(
            f"{html.escape(a.author)} {a.segments} segments ({a.events} events)"
            for a in report.authors
        )
        self.pairs_html.content = (
            f'<div class="tl-agreement" data-open="{report.disagreements}" '
            f'data-settled="{report.settled}" style="font-size:0.85em">'
            f"<div>{authors or 'no human labels yet'}</div>"
            + (
                '<table style="width:100%;border-collapse:collapse"><tr><th align=left>'
                "authors</th><th>both</th><th>agree</th><th>observed</th><th>kappa</th></tr>"
                f"{rows}</table>"
                if rows
                else ""
            )
            + f"<div>{report.disagreements} open disagreements, {report.settled} settled "
            "by a review</div></div>"
        )
        lines = []
        for item in self.open[:LISTED]:
            shown = " · shown" if item.segment_id == self.view.current else ""
            known = item.segment_id in self.app.queue
            where = self.app.queue.row(item.segment_id).log_name if known else "not in this queue"
            lines.append(
                f'<div class="tl-disagreement" data-tl-segment="{item.segment_id}" '
                'style="cursor:pointer;padding:1px 0;border-bottom:1px solid #eee">'
                f"<code>{item.segment_id[:10]}</code> {html.escape(where)}{shown}<br>"
                f"{_said(item)}</div>"
            )
        more = len(self.open) - LISTED
        tail = f"<div>… and {more} more</div>" if more > 0 else ""
        self.list_html.content = (
            f'<div style="font-size:0.85em">{"".join(lines)}{tail}</div>' if lines else ""
        )

    def _readout_html(self) -> str:
        current = self.view.current
        item = next((d for d in self.open if d.segment_id == current), None)
        if item is None:
            text = (
                f"{len(self.open)} open disagreements (click one to open it). The segment shown "
                "has none: a terrain key still settles it as a review."
            )
        else:
            text = f"<b>This segment:</b> {_said(item)}. A terrain key settles it."
        return f"<div class='tl-review' style='font-size:0.85em'>{text}</div>"

    def shown(self) -> None:
        """The view opened another segment: the readout says what its authors said, the
        list marks it."""
        if self.active and self.report is not None:
            self._draw()

    # ---------------------------------------------------------------- settling
    def settle(self, terrain: str) -> bool:
        """In reviewer mode, settle the shown segment to `terrain` (a `review` event);
        True when the key was the review's (reviewer mode on), whether or not it saved."""
        view = self.view
        labelling = view.labelling_panel
        with view.lock:
            if not self.active:
                return False
            author = labelling.author()
            segment = view.current
            if author is None or segment is None:
                return True
            session = self.app.session
            if not labelling.act(
                lambda: session.settle([segment], terrain, author, note=SETTLED_NOTE)
            ):
                return True  # refused: the status line says why
            stamp = datetime.now().astimezone().strftime("%H:%M:%S")
            labelling.say(
                f"Saved: settled segment {segment[:10]} → {terrain} (a review by {author}) at "
                f"{stamp} (1 event in the store) · U undoes it"
            )
            if labelling.advance.value:
                self._open_next(segment)
            return True

    def _open_next(self, after: str | None) -> None:
        """Open the first open disagreement after `after` in the list (not `after`)."""
        ids = [d.segment_id for d in self.open if d.segment_id in self.app.queue]
        if after in ids:
            at = ids.index(after)
            ids = ids[at + 1 :] + ids[:at]
        target = next((s for s in ids if s != after), None)
        if target is not None:
            self.view.open_segment(target)
