"""The labelling queue: which segments a session shows, in which order, with what label.

A `SegmentQueue` holds one row per segment (log, kind, member, bounds, source label) and the
labels the UI shows beside it: the current label under the `latest` rule (human and source
events, what training uses) and the latest model suggestion with its confidence. It orders
and filters the rows for the UI, finds segments by id prefix, label or log (`search`), and
counts progress. `refresh_labels` reads what the labels table gained since it last looked
(the rows of the data files added since, `Table.added`) and folds those events into the
labels it holds (`LabelFold`): a poll costs what changed, not the history. A compaction's
rewritten files hold events it knows already (folding an event twice changes nothing); where
rows went missing (a delete, a table made again) it reads the table whole.
`refresh_segments` does the same for the segments of logs ingested since (a look at the
logs and segments tables' newest versions when nothing changed). Nothing here writes.

The queue holds its segments as one Arrow table (`table`, in the base order); what the
page's first draw needs (the orders on flags and time, the filters' choices, progress, one
row) is computed from its columns, and the `SegmentRow` objects of every segment (`rows`)
are made only when first asked for (`LabelApp` has them made in the background while the
first page loads): on 10^5 segments they cost more than the rest of the queue together.

A segment that took far longer than its kind usually takes in its log (`STANDING_FACTOR`
times the median: a distance patch of a robot standing still, 43 s for 0.3 m), or that
moved far slower than its kind usually does there (a time window of a robot standing
still moves 0 m), is "standing still" and comes after the other unlabelled segments in the
default order: it is rarely worth a labeller's first look.
"""

from __future__ import annotations

import bisect
import contextlib
import functools
import json
import threading
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

from terrainlog.errors import TerrainlogError
from terrainlog.store import Store

__all__ = [
    "ORDERS",
    "STANDING_FACTOR",
    "STATES",
    "QueueError",
    "QueueFilter",
    "SegmentQueue",
    "SegmentRow",
    "detector_of",
]

ORDERS = {
    "unlabelled first": "segments with no label first, then by log and time",
    "by log": "log by log, in time order",
    "by source label": "grouped by the label the source gave",
    "disagrees with model": "where the model's suggestion differs from the label first",
    "least confident": "the model's least confident suggestions first",
    "least confident, log by log": (
        "the least confident suggestion of each log, then each log's second, and so on"
    ),
    "disagreements": "segments that people labelled differently first",
}
SPREAD_ORDER = "least confident, log by log"
STATES = ("all", "unlabelled", "labelled")
ALL = "all"
STANDING_FACTOR = 5.0  # this many times its kind's median duration (or 1/this its speed)


class QueueError(TerrainlogError):
    """The store has nothing the session could show."""


@dataclass(frozen=True)
class SegmentRow:
    """One segment as the UI knows it."""

    segment_id: str
    log_id: str
    log_name: str
    kind: str
    member: str
    start_index: int
    end_index: int
    start_ns: int
    end_ns: int
    start_m: float | None
    end_m: float | None
    source_label: str | None
    params: str

    @property
    def samples(self) -> int:
        return self.end_index - self.start_index

    @property
    def detector(self) -> str:
        """What made the segment: a contact's `channel/field` (its defining signal), else
        its kind."""
        return detector_of(self.kind, self.params)


@dataclass(frozen=True)
class QueueFilter:
    """What part of the queue to show and in what order."""

    order: str = "unlabelled first"
    log: str = ALL  # a log name or all
    source_label: str = ALL  # a source label, "(none)" or all
    state: str = ALL  # all | unlabelled | labelled
    detector: str = ALL  # a contact detector (channel/field) or all


@dataclass
class SegmentQueue:
    """Every segment a session may show, with its labels, in a stable base order."""

    table: pa.Table  # one row per segment (`SEGMENT_SCHEMA`), in the base order
    labels: dict[str, str] = field(default_factory=dict)  # segment -> label (latest rule)
    label_authors: dict[str, str] = field(default_factory=dict)
    suggestions: dict[str, tuple[str, float]] = field(default_factory=dict)  # model
    estimates: dict[str, dict[str, float]] = field(default_factory=dict)  # model attributes
    label_times: dict[str, float] = field(default_factory=dict)  # segment -> POSIX time
    label_origins: dict[str, str] = field(default_factory=dict)  # human | source:… | …
    conflicts: dict[str, list[tuple[str, str]]] = field(default_factory=dict)  # (author, label)
    cleared: set[str] = field(default_factory=set)  # a person cleared the label last
    labels_version: int | None = None
    labels_read: tuple[int, int] = (0, 0)  # data files and rows the last refresh read

    @classmethod
    def open(
        cls, store: Store, kind: str | None = None, segment_ids: set[str] | None = None
    ) -> SegmentQueue:
        """The queue of `kind` segments (every kind if None), or of `segment_ids` only."""
        seen, files = _look(store)  # before the reads: a commit between is read again
        segments = store.segments.read()
        if kind is not None:
            kinds = sorted(set(pc.unique(segments.column("kind")).to_pylist()))
            if kind not in kinds:
                raise QueueError(
                    f"{store.root}: no {kind} segments; the store has: {', '.join(kinds) or 'none'}"
                )
        queue = cls(table=_segment_table(segments.schema.empty_table(), {}))
        queue.kind, queue.only = kind, segment_ids
        queue._take_segments(segments, store.logs.read(columns=["log_id", "name"]))
        if len(queue) == 0:
            raise QueueError(f"{store.root}: no segments to label")
        queue._segments_seen, queue._segment_files = seen, files
        queue.refresh_labels(store)
        return queue

    def __post_init__(self) -> None:
        self.kind: str | None = None  # `open`'s choice, which segments of new logs join
        self.only: set[str] | None = None
        self._making = threading.RLock()  # `rows` made, the table changed: one at a time
        self._rows: list[SegmentRow] | None = None  # made from the table when first asked
        self._made: dict[str, SegmentRow] = {}  # `row`'s answers before `rows` was made
        self._log_names: dict[str, str] = {}  # log id -> name, of the logs read
        self._waiting: pa.Table | None = None  # segments whose log row has not landed yet
        self._segment_files: frozenset[str] | None = None  # the segments files read
        self._segments_seen: tuple[int | None, int | None] = (None, None)  # logs, segments
        self._labels_read = False
        self._fold = LabelFold()
        self._label_files: frozenset[str] | None = None  # the labels files folded in
        self._tally_lock = threading.RLock()
        self._tallied: _Tally | None = None  # the progress's counts (`_tally`)
        self._derive()

    def _derive(self) -> None:
        """What follows from the table: positions, standing still, twins; indexes anew."""
        table = self.table
        self._ids: list[str] = table.column("segment_id").to_pylist()
        self._position = {s: i for i, s in enumerate(self._ids)}
        still = _standing_mask(table)
        self.standing = {self._ids[i] for i in np.flatnonzero(still)}
        contacts = table.filter(pc.equal(table.column("kind"), "contact"))
        self.twins = _twins(_rows(contacts)) if contacts.num_rows else set()
        self._tallied = None  # rows came or went: the progress is counted again (`_tally`)
        self._by_log: dict[str, list[SegmentRow]] | None = None  # `of_log`'s index
        self._columns: _Columns | None = None  # `ordered`'s arrays
        self._standing_flags = still

    @property
    def rows(self) -> list[SegmentRow]:
        """Every segment as a `SegmentRow`, in the base order: made from the table once, when
        first asked for (`make_rows`)."""
        rows = self._rows
        return rows if rows is not None else self.make_rows()

    def make_rows(self) -> list[SegmentRow]:
        """Make `rows` now unless made (what `LabelApp` does in the background while the
        first page loads); the rows `row` made already are kept."""
        with self._making:
            if self._rows is None:
                made = self._made
                self._rows = [made.get(r.segment_id, r) for r in _rows(self.table)]
                self._made = {}
            return self._rows

    def add(self, row: SegmentRow, after: str | None = None) -> None:
        """A new segment (a corrected contact), placed after `after` in the base order; one
        the queue holds already (the same correction made twice) stays where it is."""
        with self._making:
            if row.segment_id in self._position:
                return
            at = self._position[after] + 1 if after in self._position else len(self)
            one = _table_of([row])
            table = self.table
            self.table = pa.concat_tables([table.slice(0, at), one, table.slice(at)])
            if self._rows is not None:
                self._rows.insert(at, row)
            self._derive()

    def refresh_segments(self, store: Store) -> list[str]:
        """Take in the segments of logs ingested since the last look (of this queue's kind;
        none for a queue of chosen segments); the ids of the segments added. Costs a look at
        the two tables' newest versions when neither changed."""
        if self.only is not None:
            return []
        seen, _files = _look(store)
        if seen == self._segments_seen:
            return []
        added = store.segments.added(self._segment_files)
        logs = store.logs.read(columns=["log_id", "name"])
        before = len(self)
        self._take_segments(added.rows, logs)
        self._segments_seen, self._segment_files = seen, added.files
        return self._ids[before:]

    def _take_segments(self, segments: pa.Table, logs: pa.Table) -> None:
        """Append the rows of `segments` (the segments table's) that this queue lacks and
        shows: those of logs in `logs`, of its kind; the others wait for their log's row
        (a commit lands segments first, its log rows last)."""
        if self._waiting is not None and self._waiting.num_rows:
            segments = pa.concat_tables(
                [self._waiting, segments.select(self._waiting.schema.names)]
            )
        names = dict(
            zip(logs.column("log_id").to_pylist(), logs.column("name").to_pylist(), strict=True)
        )
        self._log_names.update(names)
        known = pa.array(sorted(self._log_names), pa.string())
        landed = pc.is_in(segments.column("log_id"), value_set=known)
        self._waiting = segments.filter(pc.invert(landed))
        segments = segments.filter(landed)
        if self.kind is not None:
            segments = segments.filter(pc.equal(segments.column("kind"), self.kind))
        if self.only is not None:
            wanted = pa.array(sorted(self.only), pa.string())
            segments = segments.filter(pc.is_in(segments.column("segment_id"), value_set=wanted))
        if segments.num_rows == 0:
            return
        with self._making:  # `add` takes one in meanwhile (a corrected contact)
            if self._position:
                held = pa.array(list(self._position), pa.string())
                ids = segments.column("segment_id")
                segments = segments.filter(pc.invert(pc.is_in(ids, value_set=held)))
            if pc.count_distinct(segments.column("segment_id")).as_py() < segments.num_rows:
                first: dict[str, int] = {}  # a row twice (a compaction rewrote a waiting one)
                for i, segment_id in enumerate(segments.column("segment_id").to_pylist()):
                    first.setdefault(segment_id, i)
                segments = segments.take(sorted(first.values()))
            if segments.num_rows == 0:
                return
            new = _segment_table(segments, self._log_names)
            self.table = pa.concat_tables([self.table, new]) if len(self) else new
            if self._rows is not None:
                self._rows.extend(_rows(new))
            self._derive()

    def __len__(self) -> int:
        return int(self.table.num_rows)

    def __contains__(self, segment_id: object) -> bool:
        return segment_id in self._position

    def row(self, segment_id: str) -> SegmentRow:
        rows = self._rows
        at = self._position[segment_id]
        if rows is not None:
            return rows[at]
        made = self._made.get(segment_id)
        if made is None:  # one row from the table: `rows` is not made yet
            made = self._made[segment_id] = _rows(self.table.slice(at, 1))[0]
        return made

    def log_ids(self) -> list[str]:
        """The logs of the queue's segments, in the base order of their first segment."""
        return list(pc.unique(self.table.column("log_id")).to_pylist())

    def refresh_labels(self, store: Store) -> bool:
        """Fold in the label events added since the last refresh; True when the labels
        table changed (a new version)."""
        added = store.labels.added(self._label_files)
        files, rows = added.read, added.rows.num_rows
        if added.whole or self._label_files is None:
            self._rebuild(added.rows)
        else:
            touched = self._fold.fold(added.rows)
            if added.removed and added.live_rows != len(self._fold.seen):
                added = store.labels.added(None)  # rows went (a delete): the whole table
                files, rows = files + added.read, rows + added.rows.num_rows
                self._rebuild(added.rows)
            else:
                self._fold.apply(self, touched)
        self.labels_read = (files, rows)
        self._label_files = added.files
        changed = added.version != self.labels_version or not self._labels_read
        self.labels_version = added.version
        self._labels_read = True
        return changed

    def _rebuild(self, events: pa.Table) -> None:
        """The labels from `events`, the whole table, anew."""
        self._fold = LabelFold()
        touched = self._fold.fold(events)
        self.labels, self.label_authors, self.label_origins = {}, {}, {}
        self.label_times, self.suggestions, self.estimates = {}, {}, {}
        self.conflicts, self.cleared = {}, set()
        self._tallied = None
        self._fold.apply(self, touched)

    def ordered(self, where: QueueFilter) -> list[str]:
        """Segment ids that pass `where`, in its order. The orders on flags and time
        ("unlabelled first", "by log", "disagreements") and the filters are sorted as
        arrays (`_Columns`): a page's first draw waits for its order, on 10^5 segments."""
        key = _ORDER_KEYS.get(where.order)
        if key is None:
            raise QueueError(f"unknown order {where.order!r}; orders: {', '.join(ORDERS)}")
        if self._columns is None:
            self._columns = _Columns(self)
        columns = self._columns
        chosen = np.flatnonzero(columns.passes(self, where))
        flags = columns.flags(self, where.order, chosen)
        if flags is None:
            rows = sorted((self.row(columns.ids[i]) for i in chosen), key=lambda r: key(self, r))
            if where.order == SPREAD_ORDER:  # the segments without a suggestion stay last
                guessed = [r for r in rows if r.segment_id in self.suggestions]
                rows = _log_by_log(guessed) + rows[len(guessed) :]
            return [r.segment_id for r in rows]
        at = chosen[np.lexsort((columns.time_rank[chosen], *reversed(flags)))]
        return [columns.ids[i] for i in at]

    def _passes(self, row: SegmentRow, where: QueueFilter) -> bool:
        if where.log not in (ALL, row.log_name):
            return False
        if where.source_label not in (ALL, row.source_label or "(none)"):
            return False
        if where.detector not in (ALL, row.detector):
            return False
        if where.detector == ALL and row.segment_id in self.twins:
            return False  # another detector's contact shows this stance
        if where.state == "unlabelled":  # work left: a cleared (reviewed) segment is done
            return row.segment_id not in self.labels and row.segment_id not in self.cleared
        return where.state == ALL or row.segment_id in self.labels

    def search(self, query: str, first: Sequence[str] = (), limit: int | None = None) -> list[str]:
        """Segments matching `query`: an id prefix, a label (current, source or the model's),
        or part of a log name (case ignored); those in `first` (a view's order) lead, in
        its order, then the rest in the base order; at most `limit` (None: all)."""
        wanted = query.strip().lower()
        if not wanted:
            return []
        rank = {s: i for i, s in enumerate(first)}
        hits = [r for r in self.rows if self._matches(r, wanted)]
        hits.sort(key=lambda r: rank.get(r.segment_id, len(rank) + self._position[r.segment_id]))
        return [r.segment_id for r in hits[:limit]]

    def _matches(self, row: SegmentRow, wanted: str) -> bool:
        suggestion = self.suggestions.get(row.segment_id)
        labels = {self.labels.get(row.segment_id), row.source_label, suggestion and suggestion[0]}
        return (
            row.segment_id.startswith(wanted)
            or wanted in {str(label).lower() for label in labels if label}
            or wanted in row.log_name.lower()
        )

    def following(self, segment_id: str, count: int) -> list[str]:
        """`segment_id` and the next `count - 1` segments of its log, kind, member and
        detector, in time order (a run of consecutive patches)."""
        row = self.row(segment_id)
        group = (row.log_id, row.kind, row.member, row.detector)
        same = sorted(
            (r for r in self.rows if (r.log_id, r.kind, r.member, r.detector) == group),
            key=lambda r: (r.start_index, r.end_index, r.segment_id),
        )
        at = same.index(row)  # the segment itself first, whatever shares its start
        return [r.segment_id for r in same[at : at + max(count, 1)]]

    def of_log(self, log_id: str) -> list[SegmentRow]:
        """The rows of `log_id`, in the base order (indexed once per change of the rows: a
        switch asks for its log's rows, and a scan of 10^5 rows per switch shows)."""
        if self._by_log is None:
            by_log: dict[str, list[SegmentRow]] = {}
            for r in self.rows:
                by_log.setdefault(r.log_id, []).append(r)
            self._by_log = by_log
        return list(self._by_log.get(log_id, ()))

    def reviewed(self) -> int:
        """Segments whose current label a person gave (or cleared: a contact rejected or
        replaced counts as reviewed), as apart from labels the source gave."""
        return self._tally().reviewed

    def progress(self) -> tuple[int, int, list[tuple[str, int]]]:
        """(labelled, total, [(label, count)] by count) over the whole queue."""
        tally = self._tally()
        with self._tally_lock:
            counts = sorted(tally.counts.items(), key=lambda kv: (-kv[1], kv[0]))
        return sum(n for _label, n in counts), len(self), counts

    # The progress is redrawn on every switch of every page: its counts are kept up to date
    # per labelled segment (`LabelFold.apply`), counted whole only when rows come or go.
    def _tally(self) -> _Tally:
        with self._tally_lock:
            if self._tallied is None:
                tally = _Tally()
                for segment in set(self.labels) | set(self.cleared):
                    tally.add(self._mark(segment), 1)
                self._tallied = tally
            return self._tallied

    def _mark(self, segment: str) -> tuple[str | None, bool]:
        """What `segment` counts for in the progress: its label and whether a person
        reviewed it (nothing for a segment this queue does not hold)."""
        if segment not in self._position:
            return None, False
        human = self.label_origins.get(segment) == "human" or segment in self.cleared
        return self.labels.get(segment), human

    @contextlib.contextmanager
    def changing(self, segments: Iterable[str]) -> Iterator[None]:
        """Around a change of `segments`' labels (a poll's events folded in, a save shown
        at once): the progress's tally moves from their marks before to their marks after,
        and no count of the whole runs meanwhile."""
        with self._tally_lock:
            tally = self._tallied
            before = {s: self._mark(s) for s in segments} if tally is not None else {}
            yield
            if tally is not None and tally is self._tallied:
                for segment, old in before.items():
                    tally.add(old, -1)
                    tally.add(self._mark(segment), 1)

    def last_said(self, author: str) -> tuple[str, str | None, float] | None:
        """`author`'s latest label event read from the store (segment, label or None for a
        clearing, time in s since the epoch); None when they have none."""
        best: tuple[int, str, str, str | None] | None = None
        for segment, said in self._fold.people.items():
            event = said.get(author)
            if event is not None and (best is None or event[:2] > best[:2]):
                best = (event[0], event[1], segment, event[2])
        return None if best is None else (best[2], best[3], best[0] / 1e6)

    def detectors(self) -> list[str]:
        return self._distinct("detector")

    def log_names(self) -> list[str]:
        return self._distinct("log_name")

    def source_labels(self) -> list[str]:
        return self._distinct("source_label", "(none)")

    def _distinct(self, column: str, none: str = "") -> list[str]:
        """The values of one column of the table, sorted (with `none`, nulls and empty ones
        as `none`): the filters' choices, without the rows."""
        values = pc.unique(self.table.column(column)).to_pylist()
        return sorted({(v or none) if none else str(v) for v in values})


_Decided = tuple[int, str, str | None, str, str]  # time (us), event id, label, author, origin
_Model = tuple[int, str, str | None, float | None, str | None]  # …, label, confidence, attrs
_Said = tuple[int, str, str | None]  # time (us), event id, label


class LabelFold:
    """The events that decide what the queue shows, per segment, folded in event by event:
    the latest human, review or source event (the `latest` rule), the latest model event, and each
    person's latest event (disagreements); latest by time, then event id, as
    `labels.current.resolve`. Folding an event again changes nothing."""

    def __init__(self) -> None:
        self.seen: set[str] = set()  # event ids folded in
        self.decided: dict[str, _Decided] = {}
        self.model: dict[str, _Model] = {}
        self.people: dict[str, dict[str, _Said]] = {}

    def fold(self, events: pa.Table) -> set[str]:
        """Fold in `events` (rows of the labels table); the segments whose events came."""
        if events.num_rows == 0:
            return set()
        times = pc.cast(pc.cast(events.column("time"), pa.timestamp("us")), pa.int64())
        columns = [
            events.column(c).to_pylist()
            for c in ("event_id", "segment_id", "label", "author", "origin", "confidence")
        ]
        attributes = events.column("attributes").to_pylist()
        touched = set()
        for i, (event, segment, label, author, origin, confidence) in enumerate(
            zip(*columns, strict=True)
        ):
            if event in self.seen:
                continue
            self.seen.add(event)
            touched.add(segment)
            stamp = (times[i].as_py(), event)
            if origin in ("human", "review", "source"):  # the `latest` rule's origins
                best = self.decided.get(segment)
                if best is None or stamp > best[:2]:
                    self.decided[segment] = (*stamp, label, author, origin)
            elif origin.startswith("model:"):
                guess = self.model.get(segment)
                if guess is None or stamp > guess[:2]:
                    self.model[segment] = (*stamp, label, confidence, attributes[i])
            if origin == "human":
                said = self.people.setdefault(segment, {})
                if author not in said or stamp > said[author][:2]:
                    said[author] = (*stamp, label)
        return touched

    def apply(self, queue: SegmentQueue, segments: set[str]) -> None:
        """Set what `queue` shows for `segments` from the events folded in."""
        with queue.changing(segments):
            self._set(queue, segments)

    def _set(self, queue: SegmentQueue, segments: set[str]) -> None:
        for segment in segments:
            decided = self.decided.get(segment)
            if decided is not None and decided[2] is not None:
                queue.labels[segment], queue.label_authors[segment] = decided[2], decided[3]
                queue.label_origins[segment] = decided[4]
                queue.label_times[segment] = decided[0] / 1e6
            else:
                for held in (queue.labels, queue.label_authors, queue.label_origins):
                    held.pop(segment, None)
                queue.label_times.pop(segment, None)
            if decided is not None and decided[2] is None and decided[4] == "human":
                queue.cleared.add(segment)
            else:
                queue.cleared.discard(segment)
            guess = self.model.get(segment)
            if guess is not None and guess[2] is not None:
                confidence = np.nan if guess[3] is None else float(guess[3])
                queue.suggestions[segment] = (guess[2], confidence)
                if guess[4]:
                    queue.estimates[segment] = {
                        k: float(v) for k, v in json.loads(guess[4]).items()
                    }
                else:
                    queue.estimates.pop(segment, None)
            else:
                queue.suggestions.pop(segment, None)
                queue.estimates.pop(segment, None)
            said = self.people.get(segment, {})
            pairs = [(a, s[2]) for a, s in sorted(said.items()) if s[2] is not None]
            if len({label for _a, label in pairs}) > 1:
                queue.conflicts[segment] = [(a, str(label)) for a, label in pairs]
            else:
                queue.conflicts.pop(segment, None)


@dataclass
class _Tally:
    """The progress's counts: segments per current label, and segments a person reviewed."""

    counts: Counter[str] = field(default_factory=Counter)
    reviewed: int = 0

    def add(self, mark: tuple[str | None, bool], sign: int) -> None:
        label, human = mark
        if label is not None:
            self.counts[label] += sign
            if self.counts[label] == 0:
                del self.counts[label]
        self.reviewed += sign * int(human)


class _Columns:
    """The queue's segments as arrays for `ordered`, from its table (no `SegmentRow`): the
    fixed fields (made again when the table changes), the label-dependent flags read from
    the queue's dicts at each call."""

    def __init__(self, queue: SegmentQueue) -> None:
        table = queue.table
        self.ids = queue._ids
        self.id_array = table.column("segment_id")
        self.log_name = table.column("log_name")
        source = table.column("source_label")
        source = pc.if_else(pc.equal(source, ""), "(none)", source)
        self.source = pc.fill_null(source, "(none)")
        self.detector = table.column("detector")
        twins = pa.array(sorted(queue.twins), pa.string())
        self.twin = _bools(pc.is_in(self.id_array, value_set=twins))
        self.standing = queue._standing_flags
        # _time_key's order (log name, kind, member, start, id) as one rank per row
        keys = ["log_name", "kind", "member", "start_index", "segment_id"]
        by_time = pc.sort_indices(table.select(keys), sort_keys=[(k, "ascending") for k in keys])
        self.time_rank = np.empty(table.num_rows, dtype=np.int64)
        self.time_rank[by_time.to_numpy()] = np.arange(table.num_rows)

    def _has(self, *held: Iterable[str]) -> npt.NDArray[np.bool_]:
        """Per row: its id is in one of `held` (copied first: a poll may change them)."""
        wanted = pa.array([s for h in held for s in list(h)], pa.string())
        return _bools(pc.is_in(self.id_array, value_set=wanted))

    def passes(self, queue: SegmentQueue, where: QueueFilter) -> npt.NDArray[np.bool_]:
        """`SegmentQueue._passes` for every row at once."""
        keep = np.ones(len(self.ids), dtype=np.bool_)
        if where.log != ALL:
            keep &= _bools(pc.equal(self.log_name, where.log))
        if where.source_label != ALL:
            keep &= _bools(pc.equal(self.source, where.source_label))
        if where.detector != ALL:
            keep &= _bools(pc.equal(self.detector, where.detector))
        else:
            keep &= ~self.twin  # another detector's contact shows this stance
        if where.state == "unlabelled":  # work left: a cleared (reviewed) segment is done
            keep &= ~self._has(queue.labels, queue.cleared)
        elif where.state != ALL:
            keep &= self._has(queue.labels)
        return keep

    def flags(
        self, queue: SegmentQueue, order: str, chosen: npt.NDArray[np.int64]
    ) -> list[npt.NDArray[np.bool_]] | None:
        """The keys before the time of `order` for rows `chosen` (False sorts first);
        None for an order sorted by its key function."""
        if order == "by log":
            return []
        if order == "unlabelled first":
            return [self._has(queue.labels, queue.cleared)[chosen], self.standing[chosen]]
        if order == "disagreements":
            return [~self._has(queue.conflicts)[chosen]]
        return None


TWIN_OVERLAP = 0.5  # two detectors' contacts overlapping this much of the shorter: one stance


def _twins(rows: Sequence[SegmentRow]) -> set[str]:
    """Contacts another detector found too: the same log and leg, overlapping by at least
    `TWIN_OVERLAP` of the shorter. The first detector's (by name) stands for the stance;
    the others' are its twins, left out of a view of every detector."""
    legs: dict[tuple[str, str], list[SegmentRow]] = {}
    for row in rows:
        if row.kind == "contact":
            legs.setdefault((row.log_id, row.member), []).append(row)
    twins: set[str] = set()
    for group in legs.values():
        if len({r.detector for r in group}) < 2:
            continue
        kept: list[SegmentRow] = []  # the stances so far, by start
        starts: list[int] = []
        for row in sorted(group, key=lambda r: (r.detector, r.start_index)):
            at = bisect.bisect_left(starts, row.start_index)
            near = kept[max(at - 2, 0) : at + 2]
            if any(_overlap(row, k) for k in near if k.detector != row.detector):
                twins.add(row.segment_id)
            else:
                kept.insert(at, row)
                starts.insert(at, row.start_index)
    return twins


def _overlap(a: SegmentRow, b: SegmentRow) -> bool:
    shared = min(a.end_index, b.end_index) - max(a.start_index, b.start_index)
    shorter = min(a.end_index - a.start_index, b.end_index - b.start_index)
    return shared > 0 and shared >= TWIN_OVERLAP * shorter


@functools.lru_cache(maxsize=65536)
def detector_of(kind: str, params: str) -> str:
    """A contact's `channel/field` from its params, else its kind; cached (a queue asks for
    every row's detector when it filters, and segments of one detector share their params)."""
    try:
        decoded = json.loads(params)
    except ValueError:
        return kind
    if isinstance(decoded, dict) and "channel" in decoded and "field" in decoded:
        return f"{decoded['channel']}/{decoded['field']}"
    return kind


def _time_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    return (row.log_name, row.kind, row.member, row.start_index, row.segment_id)


def _unlabelled_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    done = row.segment_id in queue.labels or row.segment_id in queue.cleared
    return (done, row.segment_id in queue.standing, *_time_key(queue, row))


def _source_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    return (row.source_label or "~", *_time_key(queue, row))


def _disagree_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    suggestion = queue.suggestions.get(row.segment_id)
    label = queue.labels.get(row.segment_id)
    disagrees = suggestion is not None and suggestion[0] != label
    confidence = suggestion[1] if suggestion else np.inf
    return (not disagrees, confidence, *_time_key(queue, row))


def _conflict_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    return (row.segment_id not in queue.conflicts, *_time_key(queue, row))


def _confidence_key(queue: SegmentQueue, row: SegmentRow) -> tuple[Any, ...]:
    suggestion = queue.suggestions.get(row.segment_id)
    return (suggestion is None, suggestion[1] if suggestion else 0.0, *_time_key(queue, row))


def _log_by_log(rows: list[SegmentRow]) -> list[SegmentRow]:
    """`rows` (in confidence order) dealt out log by log: each log's first, in the order
    their first came, then each log's second… A batch of labels then covers many runs, not
    the few runs one model happens to doubt most."""
    rank: dict[str, int] = {}
    depth = []
    for row in rows:
        depth.append(rank.get(row.log_id, 0))
        rank[row.log_id] = depth[-1] + 1
    dealt = sorted(range(len(rows)), key=lambda i: (depth[i], i))
    return [rows[i] for i in dealt]


_ORDER_KEYS = {
    "unlabelled first": _unlabelled_key,
    "by log": _time_key,
    "by source label": _source_key,
    "disagrees with model": _disagree_key,
    "least confident": _confidence_key,
    SPREAD_ORDER: _confidence_key,
    "disagreements": _conflict_key,
}


def _look(store: Store) -> tuple[tuple[int | None, int | None], frozenset[str]]:
    """The newest versions of the logs and segments tables and the segments' live files,
    from their cheap scans (no data file read)."""
    logs = store.logs.scan().newest if store.logs.exists() else None
    if not store.segments.exists():
        return (logs, None), frozenset()
    scan = store.segments.scan()
    return (logs, scan.newest), frozenset(scan.live)


def _standing_mask(table: pa.Table) -> npt.NDArray[np.bool_]:
    """Per row of a queue's table: the robot stood still through it. A segment lasting over
    STANDING_FACTOR times the median of its log, kind and detector (a distance patch the
    robot stood through), or, where the distance travelled is known, moving at under
    1/STANDING_FACTOR of the median speed there (a time window: fixed in time, it moves
    0 m while the robot stands)."""
    n = table.num_rows
    if n == 0:
        return np.zeros(0, dtype=np.bool_)
    group = pc.binary_join_element_wise(
        table.column("log_id"), table.column("kind"), table.column("detector"), "\x00"
    )
    codes = pc.index_in(group, value_set=pc.unique(group)).to_numpy(zero_copy_only=False)
    start, end = (table.column(c).to_numpy() for c in ("start_ns", "end_ns"))
    durations = (end - start).astype(np.float64)
    slow = durations > STANDING_FACTOR * _group_median(codes, durations)[codes]
    start_m, end_m = (
        pc.fill_null(table.column(c), np.nan).to_numpy(zero_copy_only=False)
        for c in ("start_m", "end_m")
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.abs(end_m.astype(np.float64) - start_m) / np.where(
            durations > 0, durations, np.nan
        )
        usual = _group_median(codes, speed)[codes]
        crawling = speed * STANDING_FACTOR < usual  # NaN (no distance) compares False
    return np.asarray(slow | crawling, dtype=np.bool_)


def _group_median(codes: npt.NDArray[Any], values: npt.NDArray[np.float64]) -> npt.NDArray[Any]:
    """The median of `values` per group code (`np.median` of each group's finite values;
    NaN for a group without any)."""
    groups = int(codes.max()) + 1 if len(codes) else 0
    medians = np.full(groups, np.nan)
    finite = np.isfinite(values)
    codes, values = codes[finite], values[finite]
    if len(values) == 0:
        return medians
    order = np.lexsort((values, codes))
    codes, values = codes[order], values[order]
    counts = np.bincount(codes, minlength=groups)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    present = counts > 0
    lo = starts[present] + (counts[present] - 1) // 2
    hi = starts[present] + counts[present] // 2
    medians[present] = (values[lo] + values[hi]) / 2
    return medians


SEGMENT_SCHEMA = pa.schema(
    [
        pa.field("segment_id", pa.string()),
        pa.field("log_id", pa.string()),
        pa.field("log_name", pa.string()),
        pa.field("kind", pa.string()),
        pa.field("member", pa.string()),
        pa.field("start_index", pa.int64()),
        pa.field("end_index", pa.int64()),
        pa.field("start_ns", pa.int64()),
        pa.field("end_ns", pa.int64()),
        pa.field("start_m", pa.float64()),
        pa.field("end_m", pa.float64()),
        pa.field("source_label", pa.string()),
        pa.field("params", pa.string()),
        pa.field("detector", pa.string()),
    ]
)  # a queue's table: `SegmentRow`'s fields and the detector


def _segment_table(segments: pa.Table, names: dict[str, str]) -> pa.Table:
    """A queue's table (`SEGMENT_SCHEMA`) from rows of the segments table, with each log's
    name from `names` (its id where it has none), all in Arrow: the detector decoded once
    per distinct kind and params."""
    log_ids = pc.cast(segments.column("log_id"), pa.string())
    keys = sorted(names)
    at = pc.index_in(log_ids, value_set=pa.array(keys, pa.string()))
    found = pc.take(pa.array([names[k] for k in keys], pa.string()), at)
    made = pc.binary_join_element_wise(segments.column("kind"), segments.column("params"), "\x00")
    distinct = pc.unique(made)
    detectors = [detector_of(*str(v).split("\x00", 1)) for v in distinct.to_pylist()]
    detector = pc.take(pa.array(detectors, pa.string()), pc.index_in(made, value_set=distinct))
    columns = {
        name: segments.column(name)
        for name in SEGMENT_SCHEMA.names
        if name in segments.column_names
    }
    columns.update(
        log_id=log_ids,
        log_name=pc.coalesce(found, log_ids),
        source_label=segments.column("label"),
        detector=detector,
    )
    return pa.table([columns[n] for n in SEGMENT_SCHEMA.names], schema=SEGMENT_SCHEMA)


def _table_of(rows: Sequence[SegmentRow]) -> pa.Table:
    """A queue's table of `rows`."""
    data = {n: [getattr(r, n) for r in rows] for n in SEGMENT_SCHEMA.names if n != "detector"}
    data["detector"] = [r.detector for r in rows]
    return pa.table(data, schema=SEGMENT_SCHEMA)


def _bools(values: pa.ChunkedArray | pa.Array) -> npt.NDArray[np.bool_]:
    """An Arrow boolean column as numpy (nulls as False)."""
    return np.asarray(pc.fill_null(values, False).to_numpy(zero_copy_only=False), dtype=np.bool_)


def _rows(table: pa.Table) -> list[SegmentRow]:
    """One `SegmentRow` per row of a queue's table, built column-wise (10^5 rows in a
    fraction of a second, made after the page's first draw)."""
    names = [n for n in SEGMENT_SCHEMA.names if n != "detector"]
    return list(map(SegmentRow, *(table.column(n).to_pylist() for n in names)))
