"""The labelling actions of a session, independent of the browser.

Every action writes to the store and only then returns; the UI shows "saved" after that. An
action that writes one table is one Delta commit of label events (retried against other
writers); an action that writes two is one store transaction (`Store.transaction`), so a
kill at any point leaves the store as before the action or as after it. The queue is updated
from what was committed, after it was, so the author sees it at once, and other sessions see
it at their next poll of the labels table.

- `label`: one terrain for one or several segments (a run of consecutive patches);
- `undo`: an event that puts back each segment's label from before an action;
- `add_terrain`: a terrain typed in the UI joins the store's taxonomy (unclassified), as
  `terrainlog labels taxonomy add` does, before it labels anything;
- `accept` / `reject`: a contact segment's review (accept confirms its label, reject clears
  it, both with a note saying so);
- `correct`: a contact segment with moved boundaries becomes a new segment of the same
  segmentation (labelled as the old one was), and the old one is cleared: the segment row
  and both label events in one transaction, the label events last (its commit point), so
  recovery never leaves a corrected segment without its label or a cleared segment without
  its replacement.

`label` (one segment or a run of patches), `undo`, `accept` and `reject` append label events
only, all of one action in one commit: they need no journal.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.label_ui.queue import SegmentQueue, SegmentRow
from terrainlog.labels.events import LabelEvent, commit_events, event_problems, event_rows
from terrainlog.labels.taxonomy import Taxonomy, add_terrains, ensure_taxonomy, taxonomy_path
from terrainlog.segment.run import SegmentRow as StoredRow
from terrainlog.segment.run import segment_id_of
from terrainlog.store import Store

__all__ = ["Action", "LabelSession", "SessionError"]


class SessionError(TerrainlogError):
    """An action the session refuses (bad label, unknown segment, no label to accept)."""


@dataclass(frozen=True)
class Action:
    """What one action appended: its events, and the labels they replaced (for undo)."""

    kind: str  # label | undo | accept | reject | correct
    author: str
    event_ids: tuple[str, ...]
    segment_ids: tuple[str, ...]
    labels: tuple[str | None, ...]
    before: tuple[str | None, ...]
    time: datetime

    def summary(self) -> str:
        shown = ", ".join(sorted({str(label) if label else "cleared" for label in self.labels}))
        count = len(self.segment_ids)
        what = f"{count} segments" if count > 1 else "1 segment"
        return f"{self.kind}: {what} → {shown}"


class LabelSession:
    """Label actions on one store; thread-safe (one server serves many browsers)."""

    def __init__(
        self,
        store: Store,
        queue: SegmentQueue,
        taxonomy: Taxonomy | None = None,
        *,
        fixed_taxonomy: bool = False,
    ) -> None:
        self.store = store
        self.queue = queue
        self.taxonomy = taxonomy or ensure_taxonomy(store)
        self.fixed_taxonomy = fixed_taxonomy  # typed terrains must be in it already
        self._lock = threading.RLock()

    def refresh(self) -> bool:
        """Pick up events other writers appended; True when the labels changed."""
        with self._lock:
            return self.queue.refresh_labels(self.store)

    def label(
        self,
        segment_ids: Sequence[str],
        label: str,
        author: str,
        *,
        attributes: Mapping[str, float] | None = None,
        note: str | None = None,
    ) -> Action:
        """Label every segment of `segment_ids` with terrain `label`."""
        problem = self.taxonomy.check_label(label)
        if problem:  # another writer may have added it since: look again once
            self.taxonomy = ensure_taxonomy(self.store)
            problem = self.taxonomy.check_label(label)
        if problem:
            raise SessionError(problem)
        events = [
            LabelEvent(s, label, author, attributes=dict(attributes or {}), note=note or None)
            for s in segment_ids
        ]
        return self._commit("label", events)

    def add_terrain(self, name: str) -> bool:
        """Add terrain `name` to the store's taxonomy (unclassified, or the builtin's class
        for a name the builtin knows) unless it has it; True when it was added. A name that
        cannot be a terrain is a `TaxonomyError` naming the taxonomy file."""
        with self._lock:
            self.taxonomy = ensure_taxonomy(self.store)
            if name in self.taxonomy.terrains:
                return False
            if self.fixed_taxonomy:
                raise SessionError(
                    f"{taxonomy_path(self.store)}: {name!r} is not a terrain of the store's "
                    "taxonomy, and this server keeps it fixed (--fixed-taxonomy); add it with "
                    f"`terrainlog labels taxonomy add {name} --class CLASS`"
                )
            add_terrains(self.store, [name])
            self.taxonomy = ensure_taxonomy(self.store)
            return True

    def undo(self, action: Action, author: str) -> Action:
        """Put back the labels `action` replaced, as new events (history stays)."""
        events = [
            LabelEvent(s, before, author, note=f"undo of {event_id}")
            for s, before, event_id in zip(
                action.segment_ids, action.before, action.event_ids, strict=True
            )
        ]
        return self._commit("undo", events)

    def accept(self, segment_id: str, author: str, proposed: str | None = None) -> Action:
        """Confirm a contact segment and its label: the current one, else `proposed` (the
        model's suggestion or the labeller's previous label, as the UI offers it)."""
        label = self.queue.labels.get(segment_id) or proposed
        if label is None:
            raise SessionError(
                "the segment has no label to accept and nothing to propose; choose a terrain"
            )
        return self._commit(
            "accept", [LabelEvent(segment_id, label, author, note="contact accepted")]
        )

    def reject(self, segment_id: str, author: str) -> Action:
        """Reject a contact segment: its label is cleared, so no dataset takes it."""
        return self._commit(
            "reject", [LabelEvent(segment_id, None, author, note="contact rejected")]
        )

    def correct(
        self,
        segment_id: str,
        start_index: int,
        end_index: int,
        author: str,
        label: str | None = None,
    ) -> tuple[Action, SegmentRow]:
        """A new segment with bounds [start_index, end_index) in place of `segment_id`: the
        new segment's row, its label (the old one's, else `label`: what the page proposed
        for it) and the old one's clearing, in one store transaction."""
        with self._lock:
            old = self._row(segment_id)
            new = _corrected(self.store, old, start_index, end_index)
            if not 0 <= new.start_index < new.end_index:
                raise SessionError(f"bounds {start_index}..{end_index} are empty")
            if (new.start_index, new.end_index) == (old.start_index, old.end_index):
                raise SessionError("the boundaries did not move")
            events = [LabelEvent(segment_id, None, author, note=f"replaced by {new.segment_id}")]
            label = self.queue.labels.get(segment_id) or label
            if label is not None:
                note = f"boundaries corrected from {segment_id}"
                events.insert(0, LabelEvent(new.segment_id, label, author, note=note))
            stamped = self._checked(events, {segment_id, new.segment_id})
            before = self._labels_of(stamped)
            rows = event_rows(stamped)
            self._write_correction(new, rows, f"label ui: {author} corrects {segment_id}")
            self.queue.add(new, after=segment_id)
            event_ids = [str(r["event_id"]) for r in rows]
            return self._applied("correct", stamped, before, event_ids), new

    def _write_correction(
        self, new: SegmentRow, events: list[dict[str, Any]], description: str
    ) -> None:
        """The corrected segment's row (unless an earlier identical correction added it) and
        the label events, in one transaction; the events are its commit point."""
        store = self.store
        with store.lock():
            tx = store.transaction(description)
            if new.segment_id not in store.segment_ids():
                tx.append(store.segments, [_segment_record(new)], key="segment_id")
            tx.append(store.labels, events, key="event_id")
            tx.commit()

    def _row(self, segment_id: str) -> SegmentRow:
        if segment_id not in self.queue:
            raise SessionError(f"unknown segment {segment_id}")
        return self.queue.row(segment_id)

    def _checked(self, events: Sequence[LabelEvent], known: set[str]) -> list[LabelEvent]:
        """`events` stamped with one time, after checking them against the taxonomy and
        `known`, the segment ids they may name."""
        if not events:
            raise SessionError("nothing to save")
        problems = [p for e in events for p in event_problems(e, self.taxonomy, known)]
        if problems:
            raise SessionError("; ".join(problems))
        now = datetime.now(UTC)
        return [replace(e, time=now) for e in events]

    def _labels_of(self, events: Sequence[LabelEvent]) -> tuple[str | None, ...]:
        return tuple(self.queue.labels.get(e.segment_id) for e in events)

    def _commit(self, kind: str, events: Sequence[LabelEvent]) -> Action:
        """Label events of segments in the queue, in one commit."""
        with self._lock:
            for event in events:
                self._row(event.segment_id)
            stamped = self._checked(events, {e.segment_id for e in events})
            before = self._labels_of(stamped)
            appended = commit_events(self.store, stamped, f"label ui: {kind} by {events[0].author}")
            return self._applied(kind, stamped, before, appended.event_ids)

    def _applied(
        self,
        kind: str,
        events: Sequence[LabelEvent],
        before: tuple[str | None, ...],
        event_ids: Sequence[str],
    ) -> Action:
        """Show the committed `events` in the queue at once; the action they make."""
        time = events[0].time or datetime.now(UTC)
        queue = self.queue
        for event in events:
            segment = event.segment_id
            if event.label is None:
                queue.labels.pop(segment, None)
                queue.label_authors.pop(segment, None)
                queue.label_origins.pop(segment, None)
                queue.label_times.pop(segment, None)
                queue.cleared.add(segment)
            else:
                queue.labels[segment] = event.label
                queue.label_authors[segment] = event.author
                queue.label_origins[segment] = "human"
                queue.label_times[segment] = time.timestamp()
                queue.cleared.discard(segment)
        return Action(
            kind=kind,
            author=events[0].author,
            event_ids=tuple(event_ids),
            segment_ids=tuple(e.segment_id for e in events),
            labels=tuple(e.label for e in events),
            before=before,
            time=time,
        )


def _corrected(store: Store, old: SegmentRow, start: int, end: int) -> SegmentRow:
    """`old` with new bounds: same log, kind, member and segmentation parameters."""
    logs = store.logs_table().to_pylist()
    row = next(r for r in logs if r["log_id"] == old.log_id)
    end = min(end, int(row["sample_count"]))
    rate, first_ns = float(row["rate_hz"]), int(row["start_ns"])
    return replace(
        old,
        segment_id=segment_id_of(old.log_id, old.params, old.member, start, end),
        start_index=start,
        end_index=end,
        start_ns=first_ns + round(start * 1e9 / rate),
        end_ns=first_ns + round((end - 1) * 1e9 / rate),  # the last sample, as segment.run
        start_m=None,
        end_m=None,
        source_label=None,
    )


def _segment_record(row: SegmentRow) -> dict[str, object]:
    """The segments table row of a corrected segment (no source label)."""
    return StoredRow(
        segment_id=row.segment_id,
        log_id=row.log_id,
        kind=row.kind,
        member=row.member,
        start_index=row.start_index,
        end_index=row.end_index,
        start_ns=row.start_ns,
        end_ns=row.end_ns,
        start_m=row.start_m,
        end_m=row.end_m,
        sample_count=row.samples,
        params=row.params,
        label=None,
        purity=None,
    ).as_row()
