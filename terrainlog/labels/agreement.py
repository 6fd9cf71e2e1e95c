"""Who agrees with whom: per-author-pair agreement, Cohen's kappa, and the disagreements a
reviewer settles.

Everything here is computed from label events (rows of the labels table, as
`events.read_events` gives them), so the labelling UI can call it on what it holds:

- a person's label of a segment is their latest `human` event on it (by time, then event id);
  a clearing event leaves them without one;
- `agreement(events)`: per pair of authors, the segments both labelled, how many they gave
  the same label, the observed agreement and Cohen's kappa over those segments;
- `author_counts(events)`: per author, the segments they label now and their events;
- `disagreements(events)`: the segments where people's labels differ, unless a `review`
  event settled them. A review settles the people's labels made before it; a person's
  event after it counts against the review's label, so a later differing label reopens the
  segment (the review and that person then disagree), a later equal one does not.

Review and model events are not people's labels: they take no part in the agreement figures.

An undo withdraws what it undoes (`withdrawn`): an event whose note is `undo of <event id>`
(the labelling UI's undo of a label, an accept, a reject or a review) takes that event back,
and one whose note is `span <span id> undone` the events of that span; the undo itself is
nobody's label either. So a person who undid their label of a segment no longer labels it
(the label the undo put back is not theirs), and a review undone no longer settles the
segment: its disagreement is open again.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from itertools import combinations
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.compute as pc

if TYPE_CHECKING:
    from terrainlog.labels.events import Appended
    from terrainlog.store import Store

__all__ = [
    "UNDO_NOTE",
    "AgreementReport",
    "AuthorCount",
    "AuthorLabel",
    "Disagreement",
    "PairAgreement",
    "agreement",
    "agreement_report",
    "author_counts",
    "cohen_kappa",
    "disagreements",
    "people_labels",
    "settle",
    "span_of",
    "undoes",
    "withdrawn",
]

HUMAN = "human"
REVIEW = "review"
UNDO_NOTE = "undo of "  # the note of an event that undoes the event it names
SPAN_NOTE = "span "  # as terrainlog.labels.spans: `span <id>`, `span <id>: …`, `span <id> undone`


@dataclass(frozen=True)
class AuthorLabel:
    """One author's deciding event on one segment: its label (None: cleared), time and id."""

    author: str
    label: str | None
    time: datetime
    event_id: str
    origin: str = HUMAN
    settled: bool = False  # made before the segment's latest review (which settled it)

    def as_json(self) -> dict[str, Any]:
        return {
            "author": self.author,
            "label": self.label,
            "time": self.time.isoformat(),
            "event_id": self.event_id,
            "origin": self.origin,
            "settled": self.settled,
        }


@dataclass(frozen=True)
class PairAgreement:
    """Two authors over the segments both of them label."""

    author_a: str
    author_b: str
    segments: int  # labelled by both
    agree: int  # of those, the same label
    observed: float | None  # agree / segments (None: no segment in common)
    kappa: float | None  # Cohen's kappa (None: no segment in common, or chance agreement 1)

    def as_json(self) -> dict[str, Any]:
        return {
            "authors": [self.author_a, self.author_b],
            "segments": self.segments,
            "agree": self.agree,
            "observed": self.observed,
            "kappa": self.kappa,
        }


@dataclass(frozen=True)
class AuthorCount:
    """What one author labels: segments with their label now, and every human event."""

    author: str
    segments: int
    events: int

    def as_json(self) -> dict[str, Any]:
        return {"author": self.author, "segments": self.segments, "events": self.events}


@dataclass(frozen=True)
class Disagreement:
    """A segment people label differently: every author's latest label (oldest first) and
    the latest review, if any (then the disagreement was reopened after it)."""

    segment_id: str
    labels: tuple[AuthorLabel, ...]
    review: AuthorLabel | None

    @property
    def open_labels(self) -> tuple[str, ...]:
        """The differing labels still standing: the review's and those given after it."""
        return _standing(self.labels, self.review)

    @property
    def settled(self) -> bool:
        return len(self.open_labels) < 2

    def as_json(self) -> dict[str, Any]:
        return {
            "segment_id": self.segment_id,
            "labels": [a.as_json() for a in self.labels],
            "review": None if self.review is None else self.review.as_json(),
            "open_labels": list(self.open_labels),
            "settled": self.settled,
        }


@dataclass(frozen=True)
class AgreementReport:
    """All of it at once: what `terrainlog labels agreement` prints."""

    authors: tuple[AuthorCount, ...]
    pairs: tuple[PairAgreement, ...]
    disagreements: int  # open ones
    settled: int  # segments people labelled differently that a review settled

    def as_json(self) -> dict[str, Any]:
        return {
            "authors": [a.as_json() for a in self.authors],
            "pairs": [p.as_json() for p in self.pairs],
            "disagreements": self.disagreements,
            "settled": self.settled,
        }


def undoes(note: str | None) -> str | None:
    """The event id an event with `note` undoes (`undo of <event id>`), else None."""
    words = note[len(UNDO_NOTE) :].split() if note and note.startswith(UNDO_NOTE) else []
    return words[0] if words else None


def span_of(note: str | None) -> tuple[str, bool] | None:
    """(span id, whether the event undoes it) of an event a span wrote (`span <id>`,
    `span <id>: note`, `span <id> undone…`), else None."""
    if not note or not note.startswith(SPAN_NOTE):
        return None
    rest = note[len(SPAN_NOTE) :]
    span = rest.split(":", 1)[0].split(" ", 1)[0]
    if not span:
        return None
    return span, rest[len(span) :].startswith(" undone")


def withdrawn(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The events of `rows` (one segment's, oldest first, with their `note`) that still stand:
    an undo takes back the event it names (or a span undo the span's events) and is dropped
    with it. An undo of an event not among them (taken back already, or never there) stands
    as an event of its own."""
    standing: list[dict[str, Any]] = []
    for row in rows:
        note = row.get("note")
        target = undoes(note)
        if target is not None:
            hit = next((i for i, r in enumerate(standing) if r["event_id"] == target), None)
            if hit is not None:
                del standing[hit]
                continue
        span = span_of(note)
        if span is not None and span[1]:
            kept = [r for r in standing if span_of(r.get("note")) != (span[0], False)]
            if len(kept) < len(standing):
                standing = kept
                continue
        standing.append(row)
    return standing


def _rows(events: pa.Table, origins: Sequence[str]) -> list[dict[str, Any]]:
    """The events of `origins` that stand (`withdrawn`: per segment, author and origin),
    oldest first (time, then event id), as dicts."""
    chosen = events.filter(pc.is_in(events.column("origin"), value_set=pa.array(list(origins))))
    columns = ["event_id", "segment_id", "label", "author", "time", "origin", "note"]
    ordered = chosen.select(columns).sort_by([("time", "ascending"), ("event_id", "ascending")])
    streams: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for row in ordered.to_pylist():
        streams.setdefault((row["segment_id"], row["author"], row["origin"]), []).append(row)
    rows = [r for stream in streams.values() for r in withdrawn(stream)]
    rows.sort(key=lambda r: (r["time"], r["event_id"]))
    return rows


def _latest(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """(segment, author) -> that author's latest event of `rows` (given oldest first)."""
    return {(r["segment_id"], r["author"]): r for r in rows}


def people_labels(events: pa.Table) -> dict[str, dict[str, str]]:
    """segment id -> {author: label}: each person's current label (latest human event, not
    cleared) of every segment someone labels."""
    out: dict[str, dict[str, str]] = {}
    for (segment, author), row in _latest(_rows(events, [HUMAN])).items():
        if row["label"] is not None:
            out.setdefault(segment, {})[author] = row["label"]
    return out


def cohen_kappa(a: Sequence[str], b: Sequence[str]) -> float | None:
    """Cohen's kappa of two raters' labels of the same items: (p_o - p_e) / (1 - p_e), p_o the
    share of items they agree on, p_e the agreement expected by chance from each rater's
    label frequencies. None without items, or when p_e is 1 (both gave one same label to
    every item: kappa is undefined)."""
    if len(a) != len(b):
        raise ValueError(f"{len(a)} labels against {len(b)}: kappa needs one pair per item")
    n = len(a)
    if n == 0:
        return None
    observed = sum(x == y for x, y in zip(a, b, strict=True)) / n
    count_a, count_b = Counter(a), Counter(b)
    expected = sum(count_a[k] * count_b[k] for k in count_a) / (n * n)
    if expected >= 1.0:
        return None
    return (observed - expected) / (1.0 - expected)


def agreement(events: pa.Table) -> list[PairAgreement]:
    """Per pair of authors (names in order, pairs sorted), over the segments both label now:
    how many, how many the same, observed agreement and Cohen's kappa. Pairs with no
    segment in common are listed too (counts 0, figures None)."""
    labels = people_labels(events)
    authors = sorted({a for by in labels.values() for a in by})
    pairs = []
    for first, second in combinations(authors, 2):
        both = [(by[first], by[second]) for by in labels.values() if first in by and second in by]
        a = [x for x, _ in both]
        b = [y for _, y in both]
        agree = sum(x == y for x, y in both)
        pairs.append(
            PairAgreement(
                author_a=first,
                author_b=second,
                segments=len(both),
                agree=agree,
                observed=agree / len(both) if both else None,
                kappa=cohen_kappa(a, b),
            )
        )
    return pairs


def author_counts(events: pa.Table) -> list[AuthorCount]:
    """Per author of human events (sorted by name): segments labelled now, events made."""
    rows = _rows(events, [HUMAN])
    made = Counter(r["author"] for r in rows)
    labelled = Counter(a for by in people_labels(events).values() for a in by)
    return [AuthorCount(a, labelled.get(a, 0), made[a]) for a in sorted(made)]


def _standing(labels: Sequence[AuthorLabel], review: AuthorLabel | None) -> tuple[str, ...]:
    """The distinct labels that still stand against each other, sorted: the review's (if any,
    and not a clearing) and those of people's events after it (all of them, without one)."""
    found = {a.label for a in labels if not a.settled and a.label is not None}
    if review is not None and review.label is not None:
        found.add(review.label)
    return tuple(sorted(found))


def _said(row: dict[str, Any], settled: bool = False) -> AuthorLabel:
    return AuthorLabel(
        author=row["author"],
        label=row["label"],
        time=row["time"],
        event_id=row["event_id"],
        origin=row["origin"],
        settled=settled,
    )


def disagreements(events: pa.Table, *, include_settled: bool = False) -> list[Disagreement]:
    """The segments where people's current labels differ and no later review settled them
    (with `include_settled`, also those a review settled: where people's latest labels and
    the review's still are not all one label), sorted by segment id. Each lists every
    author's latest human event on it (a clearing one too, with label None), oldest first,
    marked `settled` when it came before the latest review, and that review."""
    rows = _rows(events, [HUMAN, REVIEW])
    reviews: dict[str, dict[str, Any]] = {}
    people: dict[str, dict[str, dict[str, Any]]] = {}
    for row in rows:
        if row["origin"] == REVIEW:
            reviews[row["segment_id"]] = row
        else:
            people.setdefault(row["segment_id"], {})[row["author"]] = row
    found = []
    for segment in sorted(people):
        latest = sorted(people[segment].values(), key=lambda r: (r["time"], r["event_id"]))
        review_row = reviews.get(segment)
        if review_row is None and len({r["label"] for r in latest if r["label"]}) < 2:
            continue  # people agree and no review: nothing to list
        mark = None if review_row is None else (review_row["time"], review_row["event_id"])
        labels = tuple(
            _said(r, settled=mark is not None and (r["time"], r["event_id"]) < mark) for r in latest
        )
        review = None if review_row is None else _said(review_row)
        item = Disagreement(segment, labels, review)
        ever = {a.label for a in labels if a.label is not None}
        if review is not None and review.label is not None:
            ever.add(review.label)
        if len(ever) < 2:
            continue  # a review of a segment nobody disputed
        if not item.settled or include_settled:
            found.append(item)
    return found


def agreement_report(events: pa.Table) -> AgreementReport:
    """Per-author counts, per-pair agreement, and how many disagreements are open and how
    many a review settled."""
    listed = disagreements(events, include_settled=True)
    open_ = sum(not d.settled for d in listed)
    return AgreementReport(
        authors=tuple(author_counts(events)),
        pairs=tuple(agreement(events)),
        disagreements=open_,
        settled=len(listed) - open_,
    )


def settle(
    store: Store,
    segment_ids: Sequence[str],
    label: str | None,
    reviewer: str,
    *,
    note: str | None = None,
) -> Appended:
    """A reviewer's decision: one `review` event per segment (label None: the reviewer clears
    it), checked and appended in one commit like any label events (LabelError names every
    problem; nothing is appended then)."""
    from terrainlog.labels.events import LabelEvent, append_events

    events = [LabelEvent(s, label, reviewer, origin=REVIEW, note=note) for s in segment_ids]
    return append_events(store, events, description=f"labels review by {reviewer}")
