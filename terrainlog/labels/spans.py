"""Spans: a label over a time interval of one log, and the segments it labels.

A span is a row of the Delta table `tables/spans` (`SPANS_SCHEMA`): its log, its bounds in
clock samples `[start_index, end_index)` and clock time (`start_ns`, `end_ns`: the first and
the last sample's, as segments have them), the label, the kind of segments it labelled, author,
time, origin, note, the ids of the label events it wrote, and, for an undo, the span it undoes.

`label_span` writes one label event for every segment of the chosen kind that the span covers
by at least `min_overlap` of the segment's samples, with the covered share as the event's
confidence (the way a source label's purity is kept), then the span's row: one store
transaction (`Store.transaction`), the span row last, so a kill leaves the span whole or
absent. `undo_span` is a new span row that undoes it: for every segment whose label is still
the span's, an event that puts back the label from before the span (under the `latest` rule;
a clearing event where there was none); segments relabelled since keep their label. History
stays: nothing is rewritten.

The label events a span writes carry the note `span <span id>` (and after `: ` the span's own
note); every note that starts with `span ` marks an event that spans decided.

`dataset create --segments spans --length N` cuts windows from the spans (`plan_windows`):
the spans not undone are laid over each log oldest first (a later span's label wins where
two overlap), and every window of N samples on the log's grid (starting at multiples of N)
that lies wholly inside one label's stretch is a segment of kind `window` with the
parameters `{"from": "spans", "kind": "window", "length": N}`, labelled with that label by
that span's author. Windows cut before keep up with the spans: one whose label spans
decided is relabelled (or cleared, where no span covers it wholly any more) at the next cut;
one a person relabelled keeps the person's label.
"""

from __future__ import annotations

import hashlib
import json
import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from itertools import pairwise
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc

from terrainlog.labels.current import DECIDING
from terrainlog.labels.events import (
    LabelError,
    LabelEvent,
    Maintain,
    check_events,
    event_problems,
    event_rows,
)
from terrainlog.labels.taxonomy import Taxonomy, ensure_taxonomy
from terrainlog.segment.run import segment_id_of
from terrainlog.segment.spec import KINDS
from terrainlog.store import Fault, Store, StoreDamageError, Table

__all__ = [
    "MIN_OVERLAP",
    "SPANS_SCHEMA",
    "SPAN_NOTE",
    "Span",
    "SpanAction",
    "WindowPlan",
    "active_spans",
    "label_span",
    "plan_windows",
    "read_spans",
    "span_faults",
    "spans_table",
    "undo_span",
    "window_params",
    "write_windows",
]

MIN_OVERLAP = 0.5  # the share of a segment's samples a span must cover to label it
SPAN_NOTE = "span "  # how the notes of the label events that spans decided begin
TABLE = "spans"

SPANS_SCHEMA = pa.schema(
    [
        pa.field("span_id", pa.string(), nullable=False),
        pa.field("log_id", pa.string(), nullable=False),
        pa.field("start_index", pa.int64(), nullable=False),  # clock samples [start, end)
        pa.field("end_index", pa.int64(), nullable=False),
        pa.field("start_ns", pa.int64(), nullable=False),  # the first sample's clock time
        pa.field("end_ns", pa.int64(), nullable=False),  # the last sample's
        pa.field("label", pa.string(), nullable=True),  # null on an undo
        pa.field("kind", pa.string(), nullable=False),  # the kind of segments it labelled
        pa.field("author", pa.string(), nullable=False),
        pa.field("time", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("origin", pa.string(), nullable=False),
        pa.field("note", pa.string(), nullable=True),
        pa.field("event_ids", pa.list_(pa.string()), nullable=True),  # label events it wrote
        pa.field("undoes", pa.string(), nullable=True),  # the span an undo row undoes
    ]
)


@dataclass(frozen=True)
class Span:
    """One row of the spans table."""

    span_id: str
    log_id: str
    start_index: int
    end_index: int
    start_ns: int
    end_ns: int
    label: str | None
    kind: str
    author: str
    time: datetime
    origin: str
    note: str | None
    event_ids: tuple[str, ...]
    undoes: str | None

    @classmethod
    def of(cls, row: dict[str, Any]) -> Span:
        return cls(**{**row, "event_ids": tuple(row.get("event_ids") or ())})

    def row(self) -> dict[str, Any]:
        return {**vars(self), "event_ids": list(self.event_ids)}

    def as_json(self) -> dict[str, Any]:
        return {**self.row(), "time": self.time.isoformat()}


@dataclass(frozen=True)
class SpanAction:
    """What `label_span` or `undo_span` committed: the span row, and per segment it changed
    the event, the label it set, the label it replaced and the share the span covers."""

    span: Span
    segment_ids: tuple[str, ...]
    labels: tuple[str | None, ...]
    before: tuple[str | None, ...]
    overlaps: tuple[float, ...]
    kept: tuple[str, ...] = ()  # undo: segments relabelled since, left as they are

    @property
    def event_ids(self) -> tuple[str, ...]:
        return self.span.event_ids

    def as_json(self) -> dict[str, Any]:
        return {
            "span": self.span.as_json(),
            "segments": [
                {"segment_id": s, "label": label, "before": before, "overlap": overlap}
                for s, label, before, overlap in zip(
                    self.segment_ids, self.labels, self.before, self.overlaps, strict=True
                )
            ],
            "kept": list(self.kept),
        }


def spans_table(store: Store) -> Table:
    """The store's spans table (it exists once the first span is written)."""
    return Table(store.root / "tables" / TABLE, SPANS_SCHEMA)


def read_spans(store: Store, log_id: str | None = None) -> list[Span]:
    """Every span row (undo rows too), oldest first (time, then span id)."""
    table = spans_table(store).read()
    if log_id is not None:
        table = table.filter(pc.equal(table.column("log_id"), log_id))
    rows = table.sort_by([("time", "ascending"), ("span_id", "ascending")]).to_pylist()
    return [Span.of(r) for r in rows]


def active_spans(store: Store, log_id: str | None = None) -> list[Span]:
    """The spans that are not undone (nor undo rows), oldest first."""
    spans = read_spans(store, log_id)
    undone = {s.undoes for s in spans if s.undoes}
    return [s for s in spans if s.undoes is None and s.span_id not in undone]


def _log_row(store: Store, log_id: str) -> dict[str, Any]:
    logs = store.logs_table()
    hits = logs.filter(pc.equal(logs.column("log_id"), log_id)).to_pylist()
    if not hits:
        raise LabelError(f"{store.root}: no log {log_id!r} in the store")
    return dict(hits[0])


def _clock_ns(log: dict[str, Any], index: int) -> int:
    """The clock time of sample `index`, as segments compute it."""
    return int(log["start_ns"]) + round(index * (1e9 / float(log["rate_hz"])))


def _bounds(log: dict[str, Any], start_s: float, end_s: float) -> tuple[int, int]:
    """[start, end) clock samples of seconds `start_s`..`end_s` from the log's start."""
    name = f"log {log['log_id']} ({log['name']})"
    for what, value in (("start", start_s), ("end", end_s)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise LabelError(f"{name}: span {what} {value!r} is not a number of seconds")
    rate, count = float(log["rate_hz"]), int(log["sample_count"])
    duration = count / rate
    if start_s < 0 or end_s > duration + 0.5 / rate or start_s >= end_s:
        raise LabelError(
            f"{name}: span {start_s:g}..{end_s:g} s is not an interval inside the log "
            f"(0..{duration:.3f} s)"
        )
    start = max(0, round(start_s * rate))
    end = min(count, round(end_s * rate))
    if end <= start:
        raise LabelError(f"{name}: span {start_s:g}..{end_s:g} s holds no sample at {rate:g} Hz")
    return start, end


_DECIDING_COLUMNS = ["event_id", "segment_id", "label", "time", "origin"]


def _deciding(events: pa.Table, segment_ids: Sequence[str]) -> dict[str, dict[str, Any]]:
    """segment id -> the event that decides its label under the `latest` rule (a clearing
    event included) among `events`."""
    if not segment_ids or events.num_rows == 0:
        return {}
    wanted = pa.array(sorted(set(segment_ids)), pa.string())
    mine = events.filter(pc.is_in(events.column("segment_id"), value_set=wanted))
    return _decide(mine.to_pylist())


def _decide(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """segment id -> the latest of `rows` (by time, then event id) the `latest` rule admits."""
    admitted = [r for r in rows if r["origin"] in DECIDING["latest"]]
    ordered = sorted(admitted, key=lambda r: (r["time"], r["event_id"]))
    return {r["segment_id"]: r for r in ordered}


def _current(events: pa.Table, segment_ids: Sequence[str]) -> dict[str, str | None]:
    return {s: r["label"] for s, r in _deciding(events, segment_ids).items()}


def _covered(
    store: Store, log_id: str, kind: str, bounds: tuple[int, int], min_overlap: float
) -> list[tuple[str, float]]:
    """(segment id, covered share) of every segment of `kind` of the log that [start, end)
    covers by at least `min_overlap` of its samples, in order of start."""
    start, end = bounds
    columns = ["segment_id", "log_id", "kind", "start_index", "end_index", "member"]
    segments = store.segments.read(columns=columns)  # the log is in the store (`_log_row`)
    mine = segments.filter(
        pc.and_(
            pc.equal(segments.column("log_id"), log_id), pc.equal(segments.column("kind"), kind)
        )
    )
    rows = sorted(
        mine.select(["segment_id", "start_index", "end_index", "member"]).to_pylist(),
        key=lambda r: (r["start_index"], r["member"], r["segment_id"]),
    )
    found = []
    for r in rows:
        length = r["end_index"] - r["start_index"]
        overlap = min(end, r["end_index"]) - max(start, r["start_index"])
        if length > 0 and overlap > 0 and overlap / length >= min_overlap - 1e-12:
            found.append((r["segment_id"], overlap / length))
    return found


def label_span(  # noqa: PLR0917 - the span's own words: log, start, end, label, author
    store: Store,
    log_id: str,
    start_s: float,
    end_s: float,
    label: str,
    author: str,
    kind: str = "window",
    *,
    origin: str = "human",
    note: str | None = None,
    min_overlap: float = MIN_OVERLAP,
    taxonomy: Taxonomy | None = None,
    maintain: Maintain | None = None,
) -> SpanAction:
    """Label the span `start_s`..`end_s` seconds (from the log's first sample) of log `log_id`
    with terrain `label`: an event for every segment of `kind` covered by at least
    `min_overlap` of its samples (confidence: the covered share), and the span's row, in one
    transaction. A bad request raises LabelError and writes nothing."""
    if kind not in KINDS:
        raise LabelError(f"segment kind {kind!r}: expected one of {', '.join(KINDS)}")
    if not 0.0 < min_overlap <= 1.0:
        raise LabelError(f"min_overlap {min_overlap:g}: expected a share in (0, 1]")
    log = _log_row(store, log_id)
    start, end = _bounds(log, start_s, end_s)
    taxonomy = taxonomy or ensure_taxonomy(store)
    span_id = uuid.uuid4().hex
    covered = _covered(store, log_id, kind, (start, end), min_overlap)
    text = f"{SPAN_NOTE}{span_id}" + (f": {note}" if note else "")
    events = [
        LabelEvent(s, label, author, origin=origin, confidence=round(share, 6), note=text)
        for s, share in covered
    ]
    probe = LabelEvent("-", label, author, origin=origin, note=note)  # label, author, origin
    problems = event_problems(probe, taxonomy, {"-"})
    if not problems and events:
        problems = check_events(store, events, taxonomy)
    if problems:
        raise LabelError("invalid span; nothing written", problems)
    ids = [s for s, _ in covered]
    before = _current(store.labels.read(columns=_DECIDING_COLUMNS), ids)
    rows = event_rows(events)
    span = Span(
        span_id=span_id,
        log_id=log_id,
        start_index=start,
        end_index=end,
        start_ns=_clock_ns(log, start),
        end_ns=_clock_ns(log, end - 1),
        label=label,
        kind=kind,
        author=author,
        time=rows[-1]["time"] if rows else datetime.now(UTC),
        origin=origin,
        note=note,
        event_ids=tuple(r["event_id"] for r in rows),
        undoes=None,
    )
    _write(store, rows, span, f"labels span {label} on {log_id} ({author})", maintain)
    return SpanAction(
        span,
        tuple(ids),
        tuple(label for _ in ids),
        tuple(before.get(s) for s in ids),
        tuple(share for _, share in covered),
    )


def undo_span(
    store: Store,
    span_id: str,
    author: str,
    *,
    note: str | None = None,
    maintain: Maintain | None = None,
) -> SpanAction:
    """Undo span `span_id` as new events (history stays): every segment whose label is still
    the one the span set gets back its label from before the span (under the `latest` rule; a
    clearing event where it had none); segments relabelled since are kept (`kept`). The undo
    is a span row of its own (`undoes`), written with its events in one transaction."""
    spans = read_spans(store)
    target = next((s for s in spans if s.span_id == span_id), None)
    if target is None:
        raise LabelError(f"{store.root}: no span {span_id!r}")
    if target.undoes is not None:
        raise LabelError(f"span {span_id} is the undo of span {target.undoes}; it cannot be undone")
    done = next((s for s in spans if s.undoes == span_id), None)
    if done is not None:
        raise LabelError(
            f"span {span_id} was undone already (by {done.author}, span {done.span_id})"
        )
    events = store.labels.read()
    marker = f"{SPAN_NOTE}{span_id}"
    notes = events.column("note").fill_null("")
    own = events.filter(
        pc.or_(
            pc.is_in(events.column("event_id"), pa.array(list(target.event_ids), pa.string())),
            pc.or_(pc.equal(notes, marker), pc.starts_with(notes, marker + ":")),
        )
    )
    ordered = own.sort_by([("time", "ascending"), ("event_id", "ascending")])
    segments = list(dict.fromkeys(ordered.column("segment_id").to_pylist()))  # the span's order
    own_ids = set(own.column("event_id").to_pylist())
    wanted = pa.array(segments, pa.string())
    history: dict[str, list[dict[str, Any]]] = {}
    for row in events.filter(pc.is_in(events.column("segment_id"), value_set=wanted)).to_pylist():
        history.setdefault(row["segment_id"], []).append(row)
    restore: list[LabelEvent] = []
    kept: list[str] = []
    before_labels: list[str | None] = []
    restored: list[str | None] = []
    for segment in segments:
        now = _decide(history.get(segment, [])).get(segment)
        if now is None or now["event_id"] not in own_ids:
            kept.append(segment)
            continue
        stamp = (now["time"], now["event_id"])
        earlier = [
            r
            for r in history[segment]
            if (r["time"], r["event_id"]) < stamp and r["event_id"] not in own_ids
        ]
        prior = _decide(earlier).get(segment)
        label = None if prior is None else prior["label"]
        attributes = None if prior is None else prior["attributes"]
        text = f"{SPAN_NOTE}{span_id} undone" + (f": {note}" if note else "")
        restore.append(
            LabelEvent(
                segment,
                label,
                author,
                origin=target.origin,
                confidence=None if prior is None else prior["confidence"],
                note=text,
                attributes=json.loads(str(attributes)) if attributes else {},
            )
        )
        before_labels.append(now["label"])
        restored.append(label)
    taxonomy = ensure_taxonomy(store)
    problems = check_events(store, restore, taxonomy) if restore else []
    if problems:
        raise LabelError(f"undo of span {span_id}: nothing written", problems)
    rows = event_rows(restore)
    undo = Span(
        span_id=uuid.uuid4().hex,
        log_id=target.log_id,
        start_index=target.start_index,
        end_index=target.end_index,
        start_ns=target.start_ns,
        end_ns=target.end_ns,
        label=None,
        kind=target.kind,
        author=author,
        time=rows[-1]["time"] if rows else datetime.now(UTC),
        origin=target.origin,
        note=note,
        event_ids=tuple(r["event_id"] for r in rows),
        undoes=span_id,
    )
    _write(store, rows, undo, f"labels span undo {span_id} ({author})", maintain)
    return SpanAction(
        undo,
        tuple(e.segment_id for e in restore),
        tuple(restored),
        tuple(before_labels),
        tuple(1.0 for _ in restore),
        tuple(kept),
    )


def _write(
    store: Store,
    rows: list[dict[str, Any]],
    span: Span,
    description: str,
    maintain: Maintain | None,
) -> None:
    """The label events, then the span row (the commit point), in one transaction; then the
    labels table's maintenance where it is due (`maintain`, as `commit_events` runs it)."""
    from terrainlog.store.maintenance import maintain_if_due

    after = maintain or maintain_if_due

    with store.lock():
        tx = store.transaction(description)
        tx.append(store.labels, rows, key="event_id")
        tx.append(spans_table(store), [span.row()], key="span_id")
        tx.commit()
    if rows:
        after(store, store.labels)


# --- windows cut from spans (dataset create --segments spans) -------------------------------


def window_params(length: int) -> str:
    """The stored parameters of the windows of `length` samples cut from spans."""
    return json.dumps(
        {"from": "spans", "kind": "window", "length": int(length)},
        sort_keys=True,
        separators=(",", ":"),
    )


@dataclass(frozen=True)
class WindowPlan:
    """What a cut from spans adds: new window segments, and label events for new windows and
    for windows whose spans-decided label changed; `windows` counts those labelled now."""

    length: int
    segments: list[dict[str, Any]]
    events: list[dict[str, Any]]
    windows: int
    spans: int

    @property
    def empty(self) -> bool:
        return not self.segments and not self.events


def _stretches(spans: Sequence[Span], count: int) -> list[tuple[int, int, Span]]:
    """The spans of one log laid over it oldest first: [start, end) stretches of one label,
    each with the span that gave it (a later span wins where two overlap)."""
    owner: list[Span | None] = []
    cuts = sorted({0, count, *(s.start_index for s in spans), *(s.end_index for s in spans)})
    for left, right in pairwise(cuts):
        top = None
        for candidate in spans:  # oldest first: the last covering one wins
            if candidate.start_index <= left and right <= candidate.end_index:
                top = candidate
        owner.append(top)
    out: list[tuple[int, int, Span]] = []
    for (left, right), top in zip(pairwise(cuts), owner, strict=True):
        if top is None:
            continue
        if out and out[-1][2].label == top.label and out[-1][1] == left:
            newer = out[-1][2] if out[-1][2].time >= top.time else top
            out[-1] = (out[-1][0], right, newer)
        else:
            out.append((left, right, top))
    return out


def _window_event_id(span_id: str, segment_id: str) -> str:
    text = f"terrainlog-span-window|{span_id}|{segment_id}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def plan_windows(store: Store, length: int) -> WindowPlan:
    """What cutting windows of `length` samples from the store's spans would add (nothing
    is written: `write_windows` does that)."""
    if length < 1:
        raise LabelError(f"window length {length}: need at least 1 sample")
    spans = active_spans(store)
    params = window_params(length)
    logs = {r["log_id"]: r for r in store.logs_table().to_pylist()}
    segments = store.segments_table()
    stored = segments.filter(pc.equal(segments.column("params"), params))
    known = {r["segment_id"]: r for r in stored.select(["segment_id", "log_id"]).to_pylist()}
    labels = store.labels.read()
    deciding = _deciding(labels, sorted(known))
    by_log: dict[str, list[Span]] = {}
    for span in spans:
        if span.log_id in logs and span.label is not None:
            by_log.setdefault(span.log_id, []).append(span)
    wanted: dict[str, tuple[str, Span]] = {}  # window id -> (label, span)
    new_segments: list[dict[str, Any]] = []
    for log_id, mine in sorted(by_log.items()):
        log = logs[log_id]
        for left, right, span in _stretches(mine, int(log["sample_count"])):
            first = -(-left // length) * length  # the grid: multiples of `length`
            for start in range(first, right - length + 1, length):
                end = start + length
                segment = segment_id_of(log_id, params, "", start, end)
                wanted[segment] = (str(span.label), span)
                if segment not in known:
                    new_segments.append(_window_row(log, segment, params, start, end))
    taken = set(labels.column("event_id").to_pylist())
    events: list[LabelEvent] = []
    for segment, (label, span) in sorted(wanted.items(), key=lambda item: item[0]):
        now = deciding.get(segment)
        if now is not None and not _by_spans(now):
            continue  # a person relabelled it: theirs stands
        if now is not None and now["label"] == label:
            continue
        event_id = _window_event_id(span.span_id, segment)
        if event_id in taken:
            event_id = uuid.uuid4().hex  # back to this span's label after another's
        events.append(
            LabelEvent(
                segment,
                label,
                span.author,
                origin=span.origin,
                confidence=1.0,
                note=f"{SPAN_NOTE}{span.span_id}",
                event_id=event_id,
            )
        )
    for segment in sorted(set(known) - set(wanted)):
        now = deciding.get(segment)
        if now is not None and _by_spans(now) and now["label"] is not None:
            events.append(
                LabelEvent(
                    segment,
                    None,
                    now["author"],
                    origin=now["origin"],
                    note=f"{SPAN_NOTE}windows: no span covers it wholly now",
                )
            )
    return WindowPlan(
        length, new_segments, event_rows(events), len(wanted), sum(len(s) for s in by_log.values())
    )


def _by_spans(event: dict[str, Any]) -> bool:
    return str(event.get("note") or "").startswith(SPAN_NOTE)


def _window_row(
    log: dict[str, Any], segment: str, params: str, start: int, end: int
) -> dict[str, Any]:
    return {
        "segment_id": segment,
        "log_id": log["log_id"],
        "kind": "window",
        "member": "",
        "start_index": start,
        "end_index": end,
        "start_ns": _clock_ns(log, start),
        "end_ns": _clock_ns(log, end - 1),
        "start_m": None,
        "end_m": None,
        "sample_count": end - start,
        "params": params,
        "label": None,
        "purity": None,
    }


def write_windows(store: Store, plan: WindowPlan) -> None:
    """The plan's new window segments and their label events in one transaction (the events
    last: its commit point)."""
    if plan.empty:
        return
    with store.lock():
        tx = store.transaction(f"labels span windows of {plan.length} samples")
        present = store.segments.present("segment_id", [r["segment_id"] for r in plan.segments])
        tx.append(store.segments, [r for r in plan.segments if r["segment_id"] not in present])
        tx.append(store.labels, plan.events, key="event_id")
        tx.commit()


# --- store verify ----------------------------------------------------------------------


def span_faults(
    store: Store, logs: Sequence[dict[str, Any]], event_ids: set[str] | None
) -> list[Fault]:
    """The faults of the spans table's rows (`store verify`): `span-duplicate` (a span id
    twice), `span-orphan` (a span of no log, or an undo of no span), `span-outside` (bounds
    not inside its log), `span-label-missing` (label events it names that the labels table
    lacks; checked when `event_ids`, the labels table's, is given). A table that does not
    read is one `table-unreadable` fault (its damage is named by the table checks)."""
    table = spans_table(store)
    if not table.exists():
        return []
    try:
        rows = table.read().to_pylist()
    except StoreDamageError as exc:
        return [Fault(exc.code, exc.path, exc.problem)]
    where = "tables/spans"
    faults: list[Fault] = []
    ids = [r["span_id"] for r in rows]
    if len(set(ids)) != len(ids):
        faults.append(
            Fault("span-duplicate", where, f"spans: {len(ids) - len(set(ids))} duplicate span ids")
        )
    counts = {r["log_id"]: r["sample_count"] for r in logs}
    missing: list[tuple[str, str]] = []
    for r in rows:
        n = counts.get(r["log_id"])
        if n is None:
            faults.append(
                Fault("span-orphan", where, f"span {r['span_id']} points at no log ({r['log_id']})")
            )
        elif not 0 <= r["start_index"] < r["end_index"] <= n:
            faults.append(
                Fault(
                    "span-outside",
                    where,
                    f"span {r['span_id']} [{r['start_index']}, {r['end_index']}) lies outside "
                    f"its log of {n} samples",
                )
            )
        if r["undoes"] is not None and r["undoes"] not in ids:
            faults.append(
                Fault("span-orphan", where, f"span {r['span_id']} undoes no span ({r['undoes']})")
            )
        if event_ids is not None:
            missing += [(r["span_id"], e) for e in r["event_ids"] or [] if e not in event_ids]
    if missing:
        faults.append(
            Fault(
                "span-label-missing",
                where,
                f"spans: {len(missing)} label events they name are not in the labels table "
                f"(first: event {missing[0][1]} of span {missing[0][0]})",
            )
        )
    return faults
