"""The labelling queue: which segments a session shows, in which order, with what label.

A `SegmentQueue` holds one row per segment (log, kind, member, bounds, source label) and the
labels the UI shows beside it: the current label under the `latest` rule (human and source
events, what training uses) and the latest model suggestion with its confidence. It orders
and filters the rows for the UI, finds segments by id prefix, label or log (`search`), and
counts progress. `refresh_labels` reads what the labels table gained since it last looked
(the rows of the data files added since, `Table.added`) and folds those events into the
labels it holds (`LabelFold`): a poll costs what changed, not the history. A compaction's
rewritten files hold events it knows already (folding an event twice changes nothing); where
rows went missing (a delete, a table made again) it reads the table whole. Nothing here
writes.

A segment that took far longer than its kind usually takes in its log (`STANDING_FACTOR`
times the median: a distance patch of a robot standing still, 43 s for 0.3 m) is "standing
still" and comes after the other unlabelled segments in the default order: it is rarely
worth a labeller's first look.
"""

from __future__ import annotations

import bisect
import functools
import json
from collections import Counter
from collections.abc import Container, Sequence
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
    "disagreements": "segments that people labelled differently first",
}
STATES = ("all", "unlabelled", "labelled")
ALL = "all"
STANDING_FACTOR = 5.0  # a segment this many times its kind's median duration stands still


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

    rows: list[SegmentRow]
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
        segments = store.segments_table()
        if kind is not None:
            kinds = sorted(set(segments.column("kind").to_pylist()))
            if kind not in kinds:
                raise QueueError(
                    f"{store.root}: no {kind} segments; the store has: {', '.join(kinds) or 'none'}"
                )
            segments = segments.filter(pc.equal(segments.column("kind"), kind))
        if segment_ids is not None:
            segments = segments.filter(
                pc.is_in(segments.column("segment_id"), value_set=pa.array(sorted(segment_ids)))
            )
        if segments.num_rows == 0:
            raise QueueError(f"{store.root}: no segments to label")
        logs = store.logs_table().select(["log_id", "name"])
        names = dict(
            zip(logs.column("log_id").to_pylist(), logs.column("name").to_pylist(), strict=True)
        )
        rows = _rows(segments, names)
        queue = cls(rows=rows)
        queue.refresh_labels(store)
        return queue

    def __post_init__(self) -> None:
        self._position = {row.segment_id: i for i, row in enumerate(self.rows)}
        self.standing = _standing_still(self.rows)
        self.twins = _twins(self.rows)
        self._by_log: dict[str, list[SegmentRow]] | None = None  # `of_log`'s index
        self._columns: _Columns | None = None  # `ordered`'s arrays
        self._labels_read = False
        self._fold = LabelFold()
        self._label_files: frozenset[str] | None = None  # the labels files folded in

    def add(self, row: SegmentRow, after: str | None = None) -> None:
        """A new segment (a corrected contact), placed after `after` in the base order; one
        the queue holds already (the same correction made twice) stays where it is."""
        if row.segment_id in self._position:
            return
        at = self._position[after] + 1 if after in self._position else len(self.rows)
        self.rows.insert(at, row)
        self._position = {r.segment_id: i for i, r in enumerate(self.rows)}
        self.standing = _standing_still(self.rows)
        self.twins = _twins(self.rows)
        self._by_log = None
        self._columns = None

    def __len__(self) -> int:
        return len(self.rows)

    def __contains__(self, segment_id: object) -> bool:
        return segment_id in self._position

    def row(self, segment_id: str) -> SegmentRow:
        return self.rows[self._position[segment_id]]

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
            rows = [self.rows[i] for i in chosen]
            return [r.segment_id for r in sorted(rows, key=lambda r: key(self, r))]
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
        replaced counts as reviewed), as apart from labels the source gave. Counted over
        the labels held (copies: a poll may change them meanwhile), not over every row:
        each switch redraws the progress."""
        position = self._position
        people = {s for s, origin in dict(self.label_origins).items() if origin == "human"}
        return sum(1 for s in people.union(set(self.cleared)) if s in position)

    def progress(self) -> tuple[int, int, list[tuple[str, int]]]:
        """(labelled, total, [(label, count)] by count) over the whole queue."""
        position = self._position
        counts = Counter(label for s, label in dict(self.labels).items() if s in position)
        labelled = sum(counts.values())
        return labelled, len(self.rows), sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))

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
        return sorted({r.detector for r in self.rows})

    def log_names(self) -> list[str]:
        return sorted({r.log_name for r in self.rows})

    def source_labels(self) -> list[str]:
        return sorted({r.source_label or "(none)" for r in self.rows})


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


class _Columns:
    """The queue's rows as arrays for `ordered`: the fixed fields (made again when a row is
    added), the label-dependent flags read from the queue's dicts at each call."""

    def __init__(self, queue: SegmentQueue) -> None:
        rows = queue.rows
        self.ids = [r.segment_id for r in rows]
        self.log_name = np.array([r.log_name for r in rows], dtype=object)
        self.source = np.array([r.source_label or "(none)" for r in rows], dtype=object)
        self.detector = np.array([r.detector for r in rows], dtype=object)
        self.twin = np.array([r.segment_id in queue.twins for r in rows], dtype=np.bool_)
        self.standing = np.array([r.segment_id in queue.standing for r in rows], dtype=np.bool_)
        # _time_key's order (log name, kind, member, start, id) as one rank per row
        keys = pa.table(
            {
                "log": self.log_name,
                "kind": [r.kind for r in rows],
                "member": [r.member for r in rows],
                "start": [r.start_index for r in rows],
                "id": self.ids,
            }
        )
        by_time = pc.sort_indices(keys, sort_keys=[(k, "ascending") for k in keys.column_names])
        self.time_rank = np.empty(len(rows), dtype=np.int64)
        self.time_rank[by_time.to_numpy()] = np.arange(len(rows))

    def _has(self, held: Container[str]) -> npt.NDArray[np.bool_]:
        return np.fromiter((i in held for i in self.ids), dtype=np.bool_, count=len(self.ids))

    def passes(self, queue: SegmentQueue, where: QueueFilter) -> npt.NDArray[np.bool_]:
        """`SegmentQueue._passes` for every row at once."""
        keep = np.ones(len(self.ids), dtype=np.bool_)
        if where.log != ALL:
            keep &= self.log_name == where.log
        if where.source_label != ALL:
            keep &= self.source == where.source_label
        if where.detector != ALL:
            keep &= self.detector == where.detector
        else:
            keep &= ~self.twin  # another detector's contact shows this stance
        if where.state == "unlabelled":  # work left: a cleared (reviewed) segment is done
            keep &= ~(self._has(queue.labels) | self._has(queue.cleared))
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
        ids = [self.ids[i] for i in chosen]
        if order == "unlabelled first":
            done = np.array([i in queue.labels or i in queue.cleared for i in ids], dtype=np.bool_)
            return [done, self.standing[chosen]]
        if order == "disagreements":
            return [np.array([i not in queue.conflicts for i in ids], dtype=np.bool_)]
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


_ORDER_KEYS = {
    "unlabelled first": _unlabelled_key,
    "by log": _time_key,
    "by source label": _source_key,
    "disagrees with model": _disagree_key,
    "least confident": _confidence_key,
    "disagreements": _conflict_key,
}


def _standing_still(rows: Sequence[SegmentRow]) -> set[str]:
    """Segments lasting over STANDING_FACTOR times the median of their log, kind and detector:
    the robot stood still through a distance patch (a window, fixed in time, never does)."""
    groups: dict[tuple[str, str, str], list[SegmentRow]] = {}
    for row in rows:
        groups.setdefault((row.log_id, row.kind, row.detector), []).append(row)
    standing: set[str] = set()
    for group in groups.values():
        durations = np.array([r.end_ns - r.start_ns for r in group], dtype=np.float64)
        limit = STANDING_FACTOR * float(np.median(durations))
        standing.update(r.segment_id for r, d in zip(group, durations, strict=True) if d > limit)
    return standing


def _rows(segments: pa.Table, names: dict[str, str]) -> list[SegmentRow]:
    """One `SegmentRow` per row of `segments`, built column-wise (10^5 rows in a fraction of
    a second: the page's first draw waits for them)."""

    def ints(name: str) -> list[int]:
        return list(pc.cast(segments.column(name), pa.int64()).to_pylist())

    log_ids = segments.column("log_id").to_pylist()
    return list(
        map(
            SegmentRow,
            segments.column("segment_id").to_pylist(),
            log_ids,
            [names.get(log_id, log_id) for log_id in log_ids],
            segments.column("kind").to_pylist(),
            segments.column("member").to_pylist(),
            ints("start_index"),
            ints("end_index"),
            ints("start_ns"),
            ints("end_ns"),
            segments.column("start_m").to_pylist(),
            segments.column("end_m").to_pylist(),
            segments.column("label").to_pylist(),
            segments.column("params").to_pylist(),
        )
    )
