"""The segment panel: what the shown segment is (its text), moving to another one (next,
previous, past the done and the held) and this page's claim on the segment it shows."""

from __future__ import annotations

import contextlib
from typing import Any

from terrainlog.label_ui.panels.base import Panel
from terrainlog.label_ui.queue import SegmentRow

__all__ = ["NOTHING_LEFT", "SegmentPanel"]

NOTHING_LEFT = "Every segment in this view is done"  # (not a status line's words)


class SegmentPanel(Panel):
    """The segment's text, navigation and claim."""

    info: Any
    alert: Any  # over the plots: what the labeller must not miss (people disagree)

    def __init__(self, view: Any) -> None:
        super().__init__(view)
        self.claimed: str | None = None
        self.claim_labelled_at = 0.0  # the time of this page's label on `claimed` (0: none)
        self.held_by: str | None = None  # the author of another page that holds `current`
        self.nothing_left_at: str | None = None  # shown when every segment was done or held

    def build(self) -> None:
        gui = self.gui
        self.info = gui.add_markdown("")
        gui.add_button("Previous [P]").on_click(lambda _: self.step(-1))
        gui.add_button("Next [N]").on_click(lambda _: self.step(1))

    def build_alert(self) -> None:
        """The alert line, in the signals panel over the plots: it stays in view while the
        controls scroll."""
        self.alert = self.gui.add_markdown("")

    def commands(self) -> None:
        keyed, gui = self.view.keyed, self.gui
        gui.add_command("Next segment", hotkey="N").on_trigger(keyed(lambda _: self.step(1)))
        gui.add_command("Previous segment", hotkey="P").on_trigger(keyed(lambda _: self.step(-1)))

    # ---------------------------------------------------------------- navigation
    def step(self, delta: int) -> None:
        view = self.view
        with view.lock:
            ids = view.queue_panel.ids
            at = ids.index(view.current) if view.current in ids else -1
            self.move(at, delta)

    def move(self, at: int, delta: int, stay: bool = False) -> None:
        """Show the first segment after position `at` (in direction `delta`) that no other
        page holds and nobody labelled since this page opened. When every segment is held
        or done, the next one no other page holds (the plain next one if all are held),
        under an alert that nothing is left to label. `stay`: the segment shown now may be
        the one."""
        view = self.view
        ids = view.queue_panel.ids
        if not ids:
            view.show(None)
            return
        others = self.app.claims.others(view.holder)
        count = len(ids)
        free = None  # the first done segment no other page holds
        for k in range(1, count + 1):
            candidate = ids[(at + k * delta) % count]
            if candidate == view.current and count > 1 and not stay:
                continue
            held = others.get(candidate)
            if held is not None and not held.seen_by(self.app.queue.label_times.get(candidate)):
                continue  # another page's, or lingering for a label not read here yet
            if view.queue_panel.done_since_open(candidate):
                free = free or candidate
                continue
            self.nothing_left_at = None
            if view.show(candidate, claim_or_skip=True):
                return
        self.nothing_left_at = free or ids[(at + delta) % count]
        view.show(self.nothing_left_at)

    def advance_past(self, segment_id: str) -> None:
        ids = self.view.queue_panel.ids
        if segment_id in ids:
            self.move(ids.index(segment_id), 1)

    def segment_at(self, at_s: float, tolerance_s: float) -> str | None:
        """The segment of the shown log at `at_s` s (or within `tolerance_s` of it): this
        view's segments before others, the shown leg and detector before others, then the
        nearest."""
        current = self.view.current
        if current is None:
            return None
        shown = self.app.queue.row(current)
        rate = self.app.views.log(shown.log_id).rate_hz
        in_view = set(self.view.queue_panel.ids)

        def rank(r: SegmentRow) -> tuple[float, ...]:
            lo, hi = r.start_index / rate, r.end_index / rate
            gap = max(lo - at_s, at_s - hi, 0.0)
            other = (r.member, r.detector) != (shown.member, shown.detector)
            return (gap > tolerance_s, r.segment_id not in in_view, other, gap)

        near = [r for r in self.app.queue.of_log(shown.log_id) if rank(r)[0] is False]
        return min(near, key=rank).segment_id if near else None

    # ---------------------------------------------------------------- claims
    def claim_key(self) -> tuple[str, str, str]:
        return (self.view.current or "", self.view.holder, self.view.author_name())

    def release_claim(self) -> None:
        if self.claimed is not None:
            with contextlib.suppress(OSError):
                self.app.claims.release(
                    self.claimed, self.view.holder, labelled_at=self.claim_labelled_at
                )
            self.claimed, self.claim_labelled_at = None, 0.0

    def claim(self, segment_id: str) -> bool:
        """Claim `segment_id` for this page; False (and `held_by` set) when another holds it."""
        if self.claimed != segment_id:
            self.release_claim()
        taken = self.app.claims.take(
            segment_id,
            self.view.holder,
            self.view.author_name(),
            label_time=self.app.queue.label_times.get(segment_id),
        )
        if taken is None:
            other = self.app.claims.holder_of(segment_id)
            self.held_by = (other.author or "another page") if other else "another page"
            return False
        self.claimed, self.held_by = segment_id, None
        return True

    def claim_lost(self) -> None:
        """Another page took this page's segment while this server could not renew its
        claim: say who, as when a page is sent to a held segment."""
        current = self.view.current
        if current is None:
            return
        other = self.app.claims.holder_of(current)
        if other is None or other.holder == self.view.holder:
            return
        self.claimed, self.held_by = None, other.author or "another page"
        self.update_info(self.app.queue.row(current))

    # ---------------------------------------------------------------- the text
    def show_none(self) -> None:
        self.info.content = "**No segment matches the filters.**"
        self.alert.content = ""

    def update_info(self, row: SegmentRow) -> None:
        queue = self.app.queue
        ids = self.view.queue_panel.ids
        log = self.app.views.log(row.log_id)
        start_s = row.start_index / log.rate_hz
        end_s = row.end_index / log.rate_hz
        label = queue.labels.get(row.segment_id)
        by = queue.label_authors.get(row.segment_id, "")
        suggestion = queue.suggestions.get(row.segment_id)
        place = ids.index(row.segment_id) + 1 if row.segment_id in ids else 0
        distance = (
            f"  \ndistance {row.start_m:.3f} to {row.end_m:.3f} m"
            if row.start_m is not None and row.end_m is not None
            else ""
        )
        model = f"{suggestion[0]} ({suggestion[1]:.2f})" if suggestion else "none"
        model += self._estimated(row.segment_id)
        conflict = queue.conflicts.get(row.segment_id)
        extra = ""
        disagree = ""
        if conflict:
            disagree = "⚠ people disagree: " + " · ".join(f"{a} {lb}" for a, lb in conflict)
            extra += f"  \n{disagree}"
        alert = disagree
        if self.nothing_left_at == row.segment_id:
            alert = (
                f"✓ {NOTHING_LEFT}: each of its {len(ids)} segments was labelled since this "
                "page opened or is open on another page. New logs join the queue as they "
                "arrive (N looks again); this one is shown for review."
                + (f"  \n{disagree}" if disagree else "")
            )
        if self.alert.content != alert:
            self.alert.content = alert
        if self.held_by:
            extra += f"  \n⚠ {self.held_by} has this segment open on another page"
        if row.segment_id in queue.cleared:
            extra += "  \nreviewed: label cleared (rejected or replaced)"
        self.info.content = (
            f"**{row.log_name}** · {row.kind} {row.member} · {place} of {len(ids)}"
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
