"""The labelling actions of a session, independent of the browser.

Every action writes to the store and only then returns; the UI shows "saved" after that. An
action that writes one table is one Delta commit of label events (retried against other
writers); an action that writes two is one store transaction (`Store.transaction`), so a
kill at any point leaves the store as before the action or as after it. The queue is updated
from what was committed, after it was, so the author sees it at once, and other sessions see
it at their next poll of the labels table.

- `label`: one terrain for one or several segments (a run of consecutive patches);
- `undo`: an event that puts back each segment's label from before an action of the same
  author (`undo of <event id>`, origin as the action's); a segment someone relabelled since
  keeps its label (`Action.kept`); an undo is never of another author's action;
- `settle`: a reviewer's decision, one `review` event (undone like a label);
- `recent_actions`: an author's own actions still to undo, rebuilt from the store's label
  events (append-only: an undo is an event too), so that undo goes on after a restart of
  the server or on a new page.
- `add_terrain`: a terrain typed in the UI joins the store's taxonomy (unclassified), as
  `terrainlog labels taxonomy add` does, before it labels anything;
- `accept` / `reject`: a contact segment's review (accept confirms its label, reject clears
  it, both with a note saying so);
- `correct`: a contact segment with moved boundaries becomes a new segment of the same
  segmentation (labelled as the old one was), and the old one is cleared: the segment row
  and both label events in one transaction, the label events last (its commit point), so
  recovery never leaves a corrected segment without its label or a cleared segment without
  its replacement.

`label` (one segment or a run of patches), `undo`, `settle`, `accept` and `reject` append
label events only, all of one action in one commit: they need no journal. The events of
one action share one time, which is how `recent_actions` finds them again.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.label_ui.queue import SegmentQueue, SegmentRow
from terrainlog.labels.agreement import UNDO_NOTE, span_of, undoes, withdrawn
from terrainlog.labels.current import DECIDING
from terrainlog.labels.events import (
    LabelEvent,
    Maintain,
    commit_events,
    event_problems,
    event_rows,
)
from terrainlog.labels.taxonomy import Taxonomy, add_terrains, ensure_taxonomy, taxonomy_path
from terrainlog.segment.run import SegmentRow as StoredRow
from terrainlog.segment.run import segment_id_of
from terrainlog.store import Store

__all__ = ["HISTORY_LIMIT", "Action", "LabelSession", "SessionError"]

HISTORY_LIMIT = 100  # an author's actions `recent_actions` gives back, newest last
_COLUMNS = ["event_id", "segment_id", "label", "author", "time", "origin", "note"]
_KINDS = {"contact accepted": "accept", "contact rejected": "reject"}


class SessionError(TerrainlogError):
    """An action the session refuses (bad label, unknown segment, no label to accept)."""


@dataclass(frozen=True)
class Action:
    """What one action appended: its events, and the labels they replaced (as the session
    knew them then; an undo reads the store anew)."""

    kind: str  # label | undo | accept | reject | correct | span | review
    author: str
    event_ids: tuple[str, ...]
    segment_ids: tuple[str, ...]
    labels: tuple[str | None, ...]
    before: tuple[str | None, ...]
    time: datetime
    span_id: str | None = None  # a span action: the span it wrote
    kept: tuple[str, ...] = ()  # an undo: segments relabelled since, left as they are
    kept_by: tuple[str, ...] = ()  # and who relabelled them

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
        # What runs after each commit: the labels table's maintenance where due, in the
        # committing thread (None: `maintain_if_due`) or the server's `Maintainer` thread.
        self.maintain: Maintain | None = None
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

    def settle(
        self, segment_ids: Sequence[str], label: str | None, author: str, note: str | None = None
    ) -> Action:
        """A reviewer settles `segment_ids` to `label`: one `review` event each, one commit
        (as `terrainlog.labels.agreement.settle`), undone like any action."""
        if label is not None:
            problem = self.taxonomy.check_label(label)
            if problem:
                self.taxonomy = ensure_taxonomy(self.store)
                problem = self.taxonomy.check_label(label)
            if problem:
                raise SessionError(problem)
        events = [LabelEvent(s, label, author, origin="review", note=note) for s in segment_ids]
        return self._commit("review", events)

    def undo(self, action: Action, author: str) -> Action:
        """Take back `action`, `author`'s own: for each of its segments whose label is still
        the action's, an event (`undo of <event id>`, the action's origin) that puts back
        the label standing before it, read from the store now (its attributes too); a
        segment someone relabelled since keeps its label (`kept`). History stays. An
        action whose every segment was relabelled since writes nothing (no events)."""
        if action.author != author:
            raise SessionError(
                f"that action is {action.author}'s: {author} undoes only their own actions"
            )
        if action.kind in ("undo", "span"):
            raise SessionError(f"an {action.kind} action is not undone here")
        with self._lock:
            stacks = self._standing(action.segment_ids)
            origin = "review" if action.kind == "review" else "human"
            events: list[LabelEvent] = []
            kept: list[str] = []
            kept_by: list[str] = []
            for segment, event_id in zip(action.segment_ids, action.event_ids, strict=True):
                stack = stacks.get(segment, [])
                if not stack or stack[-1]["event_id"] != event_id:
                    kept.append(segment)
                    kept_by.append(str(stack[-1]["author"]) if stack else "")
                    continue
                prior = stack[-2] if len(stack) > 1 else None
                label = None if prior is None else prior["label"]
                attributes = prior["attributes"] if prior is not None and label else None
                events.append(
                    LabelEvent(
                        segment,
                        label,
                        author,
                        origin=origin,
                        note=f"{UNDO_NOTE}{event_id}",
                        attributes=json.loads(str(attributes)) if attributes else {},
                    )
                )
            if not events:
                return replace(
                    action,
                    kind="undo",
                    event_ids=(),
                    segment_ids=(),
                    labels=(),
                    before=(),
                    time=datetime.now(UTC),
                    kept=tuple(kept),
                    kept_by=tuple(kept_by),
                )
            done = self._commit("undo", events)
            return replace(done, kept=tuple(kept), kept_by=tuple(kept_by))

    def _standing(self, segment_ids: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
        """Per segment, the events that decide its label (the `latest` rule's origins) and
        still stand (`withdrawn`), oldest first, read from the store now: the last one
        decides, the one before it is what an undo of the last puts back."""
        columns = [c for c in _COLUMNS if c != "segment_id"] + ["attributes"]
        found = self.store.labels.lookup("segment_id", segment_ids, columns)
        rows = [r for r in found.to_pylist() if r["origin"] in DECIDING["latest"]]
        rows.sort(key=lambda r: (r["time"], r["event_id"]))
        by_segment: dict[str, list[dict[str, Any]]] = {}
        for row in rows:
            by_segment.setdefault(row["segment_id"], []).append(row)
        return {segment: withdrawn(stream) for segment, stream in by_segment.items()}

    def _place(self, row: dict[str, Any]) -> tuple[str, int, str]:
        segment = str(row["segment_id"])
        if segment not in self.queue:
            return ("", 0, segment)
        found = self.queue.row(segment)
        return (found.log_id, found.start_index, segment)

    def recent_actions(self, author: str, limit: int = HISTORY_LIMIT) -> list[Action]:
        """`author`'s own actions not undone yet (their `limit` latest, oldest first), rebuilt
        from their label events in the store: the events of one action share one time (a
        span's, its span id); an undo takes back the action whose event it names (a span's
        undo, the span; a span undone in the spans table is left out too). Only `human` and
        `review` events count: another author's actions are never among them."""
        found = self.store.labels.lookup("author", [author], [c for c in _COLUMNS if c != "author"])
        rows = [r for r in found.to_pylist() if r["origin"] in ("human", "review")]
        rows.sort(key=lambda r: (r["time"], r["event_id"]))
        groups: list[tuple[Any, list[dict[str, Any]]]] = []
        for row in rows:
            span = span_of(row["note"])
            target = undoes(row["note"])
            key = (
                ("span", *span)
                if span is not None
                else ("undo", row["time"], row["origin"])
                if target is not None
                else ("act", row["time"], row["origin"])
            )
            if groups and groups[-1][0] == key:
                groups[-1][1].append(row)
            else:
                groups.append((key, [row]))
        stack: list[Action] = []
        for key, members in groups:
            if key[0] == "span" and key[2]:  # a span's undo
                stack = [a for a in stack if a.span_id != key[1]]
            elif key[0] == "undo":
                targets = {undoes(r["note"]) for r in members}
                stack = [a for a in stack if not targets.intersection(a.event_ids)]
            else:  # one commit's events share a time: in the queue's time order
                members.sort(key=self._place)
                stack.append(_action_of(author, key, members))
        if any(a.span_id for a in stack):
            from terrainlog.labels.spans import read_spans

            undone = {s.undoes for s in read_spans(self.store) if s.undoes}
            stack = [a for a in stack if a.span_id not in undone]
        return stack[-limit:] if limit > 0 else []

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
            appended = commit_events(
                self.store,
                stamped,
                f"label ui: {kind} by {events[0].author}",
                maintain=self.maintain,
            )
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
        with queue.changing(e.segment_id for e in events):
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
                    queue.label_origins[segment] = event.origin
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


def _action_of(author: str, key: Any, rows: Sequence[dict[str, Any]]) -> Action:
    """The action of `author`'s events `rows` (one commit's, or one span's)."""
    notes = [r["note"] or "" for r in rows]
    if key[0] == "span":
        kind = "span"
    elif rows[0]["origin"] == "review":
        kind = "review"
    elif any(n.startswith(("replaced by ", "boundaries corrected from ")) for n in notes):
        kind = "correct"
    else:
        kind = _KINDS.get(notes[0], "label")
    return Action(
        kind=kind,
        author=author,
        event_ids=tuple(str(r["event_id"]) for r in rows),
        segment_ids=tuple(str(r["segment_id"]) for r in rows),
        labels=tuple(r["label"] for r in rows),
        before=tuple(None for _ in rows),  # unknown here; an undo reads it anew
        time=rows[-1]["time"],
        span_id=key[1] if key[0] == "span" else None,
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
