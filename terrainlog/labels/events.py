"""Label events: appended to the store's labels table, never rewritten.

An event sets a segment's label (a terrain of the store's taxonomy) or clears it (label None),
with its author, time, origin (`source`, `human`, `review`: a reviewer settling a
disagreement, or `model:<run id>`), confidence, note and numeric terrain attributes. The
current label of a segment is decided by a rule over its events
(`terrainlog.labels.current`). Appends are optimistic Delta commits: a commit that
loses a race with another writer is retried with jittered backoff, so writers in several
processes all land.

What an append checks costs the same however long the table's history: the segment ids it
names are looked up in key maps kept per process and extended by the data files added since
(`Table.key_map`, `Table.keys`), the taxonomy is read again only when its file changed, and
the commit goes through the labels `Table`'s own handle, whose damage checks look only at
the commits made since (`damage.scan_since`). After each commit the table's maintenance runs
when it is due (`store.maintenance.maintain_if_due`: small files compacted, a checkpoint).
"""

from __future__ import annotations

import json
import math
import random
import re
import time as clock
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
from deltalake.exceptions import CommitFailedError

from terrainlog.errors import TerrainlogError
from terrainlog.labels.current import resolve
from terrainlog.labels.taxonomy import Taxonomy, ensure_taxonomy, store_taxonomy
from terrainlog.store import Store
from terrainlog.store.tables import LABELS_SCHEMA, Table

__all__ = [
    "MAX_ATTEMPTS",
    "Appended",
    "LabelError",
    "LabelEvent",
    "append_events",
    "check_events",
    "commit_events",
    "current_labels",
    "event_problems",
    "event_rows",
    "known_segment_ids",
    "known_segments",
    "label_counts",
    "label_history",
    "labels_outside",
    "read_events",
    "with_segments",
]

Maintain = Callable[[Store, Table], None]  # what runs after a commit of label events

ORIGIN = re.compile(r"(source|human|review|model:[A-Za-z0-9][A-Za-z0-9._:@+-]*)\Z")
MAX_ATTEMPTS = 12  # commits of one append before giving up
DELTA_RETRIES = 3  # delta-rs retries at once, inside a commit; fewer of them and our backoff win
BACKOFF_S = 0.02
MAX_BACKOFF_S = 1.0
_SEGMENT_FIELDS = ["segment_id", "log_id", "kind", "member", "start_ns", "end_ns"]

_last_time = datetime.min.replace(tzinfo=UTC)


class LabelError(TerrainlogError):
    """Label events or a label file that cannot be taken: every problem, one per line."""

    def __init__(self, headline: str, problems: Sequence[str] = ()) -> None:
        self.headline = headline
        self.problems = list(problems)
        super().__init__("\n".join([headline, *(f"  {p}" for p in self.problems)]))


@dataclass(frozen=True)
class LabelEvent:
    """One label event. `label=None` clears the segment's label; `time` defaults to now."""

    segment_id: str
    label: str | None
    author: str
    origin: str = "human"
    confidence: float | None = None
    note: str | None = None
    attributes: Mapping[str, float] = field(default_factory=dict)
    time: datetime | None = None
    event_id: str | None = None


@dataclass(frozen=True)
class Appended:
    """What an append committed: the event ids, in order, and the commits it took."""

    event_ids: list[str]
    attempts: int


def append_events(
    store: Store,
    events: Sequence[LabelEvent],
    *,
    taxonomy: Taxonomy | None = None,
    names: Sequence[str] | None = None,
    description: str = "labels",
) -> Appended:
    """Check `events` and append them in one commit; nothing is appended if any is invalid
    (LabelError lists every problem, naming the events by `names`, default 'event N').

    Without `taxonomy`, the store's is used (the builtin default is written to the store
    first where it has none).
    """
    taxonomy = taxonomy or ensure_taxonomy(store)
    problems = check_events(store, events, taxonomy, names)
    if problems:
        raise LabelError("invalid label events; nothing appended", problems)
    return commit_events(store, events, description)


def known_segment_ids(store: Store) -> set[str]:
    """Ids of the segments of the logs in the store (as `Store.segments_table`), from the key
    maps kept per process (no table read once they are made)."""
    owners = store.segments.key_map("segment_id", "log_id")
    logs = store.logs.keys("log_id")
    return {segment for segment, log in owners.items() if log in logs}


def known_segments(store: Store, ids: Sequence[str]) -> set[str]:
    """Those of `ids` that are segments of logs in the store: a look-up per id in the key
    maps kept per process (`known_segment_ids` without building the whole set)."""
    wanted = {i for i in ids if i}
    if not wanted:
        return set()
    owners = store.segments.key_map("segment_id", "log_id")
    logs = store.logs.keys("log_id")
    return {i for i in wanted if owners.get(i) in logs}


def check_events(
    store: Store,
    events: Sequence[LabelEvent],
    taxonomy: Taxonomy,
    names: Sequence[str] | None = None,
) -> list[str]:
    """Every problem of `events`, each once, with the names of the events it concerns
    (default: 'event N')."""
    names = names or [f"event {i + 1}" for i in range(len(events))]
    segments = known_segments(
        store, [e.segment_id for e in events if isinstance(e.segment_id, str)]
    )
    present = _present_event_ids(store, [e.event_id for e in events if e.event_id])
    concerned: dict[str, list[str]] = {}
    seen: set[str] = set()
    for name, event in zip(names, events, strict=True):
        found = event_problems(event, taxonomy, segments)
        if event.event_id and (event.event_id in present or event.event_id in seen):
            found.append(f"event id {event.event_id!r} is already taken")
        if event.event_id:
            seen.add(event.event_id)
        for problem in found:
            concerned.setdefault(problem, []).append(name)
    return [f"{_names_text(who)}: {problem}" for problem, who in concerned.items()]


def _names_text(names: list[str], shown: int = 3) -> str:
    if len(names) <= shown + 1:
        return ", ".join(names)
    return f"{', '.join(names[:shown])} and {len(names) - shown} more"


def event_problems(event: LabelEvent, taxonomy: Taxonomy, segments: set[str]) -> list[str]:
    """What is wrong with one event, against the taxonomy and the store's segment ids."""
    problems = []
    if not event.segment_id:
        problems.append("segment_id is missing")
    elif event.segment_id not in segments:
        problems.append(f"no segment {event.segment_id!r} in the store")
    problems.extend(_label_problems(event, taxonomy))
    if not isinstance(event.author, str) or not event.author.strip():
        problems.append("author is missing")
    if not isinstance(event.origin, str) or not ORIGIN.match(event.origin):
        problems.append(f"origin {event.origin!r} is not source, human, review or model:<run id>")
    problems.extend(_confidence_problems(event.confidence))
    if event.note is not None and not isinstance(event.note, str):
        problems.append(f"note {event.note!r} is not text")
    if event.time is not None and (
        not isinstance(event.time, datetime) or event.time.utcoffset() is None
    ):
        problems.append(f"time {event.time!r} is not a datetime with a timezone")
    return problems


def _label_problems(event: LabelEvent, taxonomy: Taxonomy) -> list[str]:
    if event.label is None:
        return ["a clear event (no label) carries no attributes"] if event.attributes else []
    if not isinstance(event.label, str) or not event.label:
        return [f"label {event.label!r} is not a terrain name (None clears)"]
    problems = []
    if (problem := taxonomy.check_label(event.label)) is not None:
        problems.append(problem)
    numbers = {}
    for name, value in (event.attributes or {}).items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"attribute {name} {value!r} is not a number")
        else:
            numbers[name] = float(value)
    problems.extend(taxonomy.check_attributes(numbers))
    return problems


def _confidence_problems(confidence: Any) -> list[str]:
    if confidence is None:
        return []
    if isinstance(confidence, bool) or not isinstance(confidence, int | float):
        return [f"confidence {confidence!r} is not a number"]
    if not math.isfinite(confidence) or not 0.0 <= confidence <= 1.0:
        return [f"confidence {confidence:g} outside [0, 1]"]
    return []


def commit_events(
    store: Store,
    events: Sequence[LabelEvent],
    description: str = "labels",
    *,
    maintain: Maintain | None = None,
) -> Appended:
    """Append events already checked, in one Delta commit; then `maintain(store, table)`
    (default `maintain_if_due`, in this thread; the label server's `Maintainer` runs it in
    a thread of its own).

    A commit that keeps losing the race for the next table version (delta-rs raises
    CommitFailedError once its own retries are spent; the commit did not land) is tried
    again after a jittered, growing pause, up to MAX_ATTEMPTS times.
    """
    rows = event_rows(events)
    if not rows:
        return Appended([], 0)
    data = pa.Table.from_pylist(rows, schema=LABELS_SCHEMA)
    ids = [row["event_id"] for row in rows]
    for attempt in range(1, MAX_ATTEMPTS + 1):
        try:
            _write(store, data, description, maintain)
            return Appended(ids, attempt)
        except CommitFailedError as exc:
            if attempt == MAX_ATTEMPTS:
                raise LabelError(
                    f"{store.labels.path}: {len(ids)} label events not appended: all "
                    f"{MAX_ATTEMPTS} commits lost to concurrent writers ({exc})"
                ) from exc
            clock.sleep(_backoff(attempt))
    raise AssertionError("unreachable")


def _write(store: Store, data: pa.Table, description: str, maintain: Maintain | None) -> None:
    """One commit through the labels `Table` (its handle, its incremental damage checks, its
    head mark), then the table's maintenance where it is due."""
    from terrainlog.store.maintenance import maintain_if_due

    after = maintain or maintain_if_due

    if store.labels.exists():
        store.labels.commit(data, description, retries=DELTA_RETRIES)
    else:
        store.labels.append(data.to_pylist(), description)
    after(store, store.labels)


def _backoff(attempt: int) -> float:
    return min(MAX_BACKOFF_S, BACKOFF_S * 2.0 ** (attempt - 1)) * random.uniform(0.5, 1.5)


def _present_event_ids(store: Store, ids: Sequence[str]) -> set[str]:
    if not ids:
        return set()
    return set(ids) & store.labels.keys("event_id")


def event_rows(events: Sequence[LabelEvent]) -> list[dict[str, Any]]:
    """Labels-table rows of `events` (a fresh event id and the time now where they have none),
    e.g. to append them inside a `Store.transaction`."""
    times = _default_times(len(events))
    return [
        {
            "event_id": event.event_id or uuid.uuid4().hex,
            "segment_id": event.segment_id,
            "label": event.label,
            "author": event.author,
            "time": (event.time or default).astimezone(UTC),
            "origin": event.origin,
            "confidence": None if event.confidence is None else float(event.confidence),
            "note": event.note,
            "attributes": _attributes_json(event.attributes),
        }
        for event, default in zip(events, times, strict=True)
    ]


def _default_times(count: int) -> list[datetime]:
    """Now, one microsecond apart and after any earlier append of this process, so the events
    of one append (and of successive appends) keep their order."""
    global _last_time  # noqa: PLW0603
    start = max(datetime.now(UTC), _last_time + timedelta(microseconds=1))
    times = [start + timedelta(microseconds=i) for i in range(count)]
    if times:
        _last_time = times[-1]
    return times


def _attributes_json(attributes: Mapping[str, float]) -> str | None:
    if not attributes:
        return None
    return json.dumps({k: float(attributes[k]) for k in sorted(attributes)})


def read_events(store: Store) -> pa.Table:
    """Every label event of the store (the whole history)."""
    return store.labels.read()


def label_history(store: Store, segment_id: str) -> pa.Table:
    """The events of one segment, oldest first."""
    events = read_events(store)
    mine = events.filter(pc.equal(events.column("segment_id"), segment_id))
    return mine.sort_by([("time", "ascending"), ("event_id", "ascending")])


def current_labels(
    store: Store, rule: str = "latest", taxonomy: Taxonomy | None = None
) -> pa.Table:
    """The current label of every labelled segment of the store under `rule`, with the
    deciding event's columns, the terrain class, and the segment's log, kind, member and
    bounds (start_ns, end_ns)."""
    return with_segments(store, resolve(read_events(store), rule), taxonomy)


def with_segments(store: Store, events: pa.Table, taxonomy: Taxonomy | None = None) -> pa.Table:
    """`events` joined with their segments (events of segments not in the store are left
    out) and the class of each label, sorted by log, kind, member and start."""
    taxonomy = taxonomy or store_taxonomy(store)
    segments = store.segments_table().select(_SEGMENT_FIELDS)
    joined = events.join(segments, "segment_id", join_type="inner")
    classes = [
        None if label is None else taxonomy.class_of(label)
        for label in joined.column("label").to_pylist()
    ]
    joined = joined.append_column("class", pa.array(classes, pa.string()))
    return joined.sort_by(
        [(c, "ascending") for c in ("log_id", "kind", "member", "start_ns", "time", "event_id")]
    )


def labels_outside(store: Store, taxonomy: Taxonomy) -> dict[str, int]:
    """Labels the store's events use that `taxonomy` lacks, with their event counts."""
    labels = read_events(store).column("label").drop_null()
    counts = pc.value_counts(labels).to_pylist()
    return {
        str(c["values"]): int(c["counts"])
        for c in sorted(counts, key=lambda c: str(c["values"]))
        if c["values"] not in taxonomy.terrains
    }


def label_counts(current: pa.Table, by: str = "label") -> list[tuple[str, int]]:
    """Segments per label (or per `class`) of a `current_labels` table, most first."""
    column = current.column(by).fill_null("-")
    counts = pc.value_counts(column).to_pylist() if len(column) else []
    pairs = [(str(c["values"]), int(c["counts"])) for c in counts]
    return sorted(pairs, key=lambda p: (-p[1], p[0]))
