"""Agreement between labellers (Cohen's kappa, checked against scikit-learn's) and the
disagreements a review settles, on label events in a real store's labels table."""

from __future__ import annotations

import math
import random
import warnings
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from labelsupport import sample_store, segment_ids
from sklearn.metrics import cohen_kappa_score

from terrainlog.labels.agreement import (
    agreement,
    agreement_report,
    author_counts,
    cohen_kappa,
    disagreements,
    people_labels,
)
from terrainlog.labels.events import LabelEvent, append_events, read_events
from terrainlog.store import Store

T0 = datetime(2026, 12, 1, 9, 0, tzinfo=UTC)


@pytest.fixture
def root(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sample_store(tmp_path_factory, tmp_path)


def _at(minutes: int) -> datetime:
    return T0 + timedelta(minutes=minutes)


def _append(root: Path, *events: tuple[str, str | None, str, int, str]) -> None:
    """(segment, label, author, minute, origin) each."""
    append_events(
        Store.open(root),
        [LabelEvent(s, label, a, origin=o, time=_at(m)) for s, label, a, m, o in events],
    )


@pytest.mark.parametrize("seed", range(8))
def test_kappa_equals_scikit_learns(seed: int) -> None:
    rng = random.Random(seed)
    terrains = ["snow", "ice", "asphalt", "gravel"][: rng.randint(2, 4)]
    n = rng.randint(5, 60)
    a = [rng.choice(terrains) for _ in range(n)]
    b = [x if rng.random() < 0.6 else rng.choice(terrains) for x in a]  # some agreement
    assert cohen_kappa(a, b) == pytest.approx(cohen_kappa_score(a, b), abs=1e-12)


def test_kappa_edge_cases_against_scikit_learn() -> None:
    same = ["snow", "ice", "snow", "asphalt"]
    assert cohen_kappa(same, same) == pytest.approx(cohen_kappa_score(same, same)) == 1.0
    opposite = (["snow", "ice"] * 3, ["ice", "snow"] * 3)
    assert cohen_kappa(*opposite) == pytest.approx(cohen_kappa_score(*opposite))
    assert cohen_kappa(*opposite) == pytest.approx(-1.0)
    with warnings.catch_warnings():  # scikit-learn warns that it is undefined: nan
        warnings.simplefilter("ignore")
        assert math.isnan(cohen_kappa_score(["snow"] * 3, ["snow"] * 3))
    assert cohen_kappa(["snow"] * 3, ["snow"] * 3) is None
    assert cohen_kappa([], []) is None
    with pytest.raises(ValueError, match="3 labels against 2"):
        cohen_kappa(["a", "b", "c"], ["a", "b"])


def test_pairs_and_counts_from_the_store(root: Path) -> None:
    s = segment_ids(root)[:6]
    ana = ["snow", "snow", "ice", "asphalt", "snow", "ice"]
    ben = ["snow", "ice", "ice", "asphalt", "snow"]  # not the sixth
    _append(root, *[(seg, lb, "ana", 1, "human") for seg, lb in zip(s, ana, strict=False)])
    _append(root, *[(seg, lb, "ben", 2, "human") for seg, lb in zip(s, ben, strict=False)])
    # cara labels two, changes her mind on one, clears the other: only her latest counts
    _append(root, (s[0], "ice", "cara", 3, "human"), (s[1], "mud", "cara", 3, "human"))
    _append(root, (s[0], "snow", "cara", 4, "human"), (s[1], None, "cara", 4, "human"))
    # neither models nor reviews are people's labels
    _append(root, (s[2], "snow", "model:r1", 5, "model:r1"), (s[3], "ice", "rev", 6, "review"))
    events = read_events(Store.open(root))
    pairs = {(p.author_a, p.author_b): p for p in agreement(events)}
    assert list(pairs) == [("ana", "ben"), ("ana", "cara"), ("ben", "cara")]
    ab = pairs["ana", "ben"]
    assert (ab.segments, ab.agree) == (5, 4)
    assert ab.observed == pytest.approx(0.8)
    assert ab.kappa == pytest.approx(cohen_kappa_score(ana[:5], ben))
    ac = pairs["ana", "cara"]
    assert (ac.segments, ac.agree, ac.observed, ac.kappa) == (1, 1, 1.0, None)  # kappa: p_e 1
    counts = {c.author: (c.segments, c.events) for c in author_counts(events)}
    assert counts == {"ana": (6, 6), "ben": (5, 5), "cara": (1, 4)}
    assert people_labels(events)[s[0]] == {"ana": "snow", "ben": "snow", "cara": "snow"}


def test_a_review_settles_and_a_later_differing_label_reopens(root: Path) -> None:
    a, b, c, d = segment_ids(root)[:4]
    _append(
        root,
        (a, "snow", "ana", 1, "human"),
        (a, "ice", "ben", 2, "human"),
        (b, "snow", "ana", 1, "human"),
        (b, "ice", "ben", 2, "human"),
        (c, "snow", "ana", 1, "human"),
        (c, "snow", "ben", 2, "human"),  # agree: no disagreement
        (d, "snow", "ana", 1, "human"),
        (d, "ice", "ben", 2, "human"),
    )
    events = read_events(Store.open(root))
    found = {x.segment_id: x for x in disagreements(events)}
    assert set(found) == {a, b, d}
    assert [(x.author, x.label, x.time) for x in found[a].labels] == [
        ("ana", "snow", _at(1)),
        ("ben", "ice", _at(2)),
    ]
    assert found[a].review is None and found[a].open_labels == ("ice", "snow")
    # rev settles all three; then ana agrees with the review on b, ben differs on d
    _append(root, (a, "ice", "rev", 3, "review"), (b, "ice", "rev", 3, "review"))
    _append(root, (d, "snow", "rev", 3, "review"))
    _append(root, (b, "ice", "ana", 4, "human"), (d, "mud", "ben", 5, "human"))
    events = read_events(Store.open(root))
    (reopened,) = disagreements(events)
    assert reopened.segment_id == d
    assert reopened.review is not None and reopened.review.label == "snow"
    assert [(x.author, x.label, x.settled) for x in reopened.labels] == [
        ("ana", "snow", True),
        ("ben", "mud", False),
    ]
    assert reopened.open_labels == ("mud", "snow")
    every = {x.segment_id: x.settled for x in disagreements(events, include_settled=True)}
    assert every == {a: True, d: False}  # on b everyone says ice now: nothing to settle
    report = agreement_report(events)
    assert (report.disagreements, report.settled) == (1, 1)
    assert report.as_json()["pairs"][0]["authors"] == ["ana", "ben"]


def test_a_review_decides_under_latest_and_human_until_a_later_event(root: Path) -> None:
    from terrainlog.labels.events import current_labels

    seg = segment_ids(root)[0]
    _append(root, (seg, "snow", "ana", 1, "human"), (seg, "ice", "ben", 2, "human"))
    _append(root, (seg, "snow", "rev", 3, "review"), (seg, "mud", "model:r", 4, "model:r"))
    store = Store.open(root)

    def decided(rule: str) -> tuple[str, str]:
        (row,) = [r for r in current_labels(store, rule).to_pylist() if r["segment_id"] == seg]
        return row["label"], row["origin"]

    assert decided("latest") == decided("human") == ("snow", "review")
    assert decided("any") == ("mud", "model:r")
    _append(root, (seg, "ice", "ben", 5, "human"))
    assert decided("latest") == decided("human") == ("ice", "human")


def test_settle_appends_review_events_or_nothing(root: Path) -> None:
    from terrainlog.labels.agreement import settle
    from terrainlog.labels.events import LabelError

    a, b = segment_ids(root)[:2]
    _append(root, (a, "snow", "ana", 1, "human"), (a, "ice", "ben", 2, "human"))
    store = Store.open(root)
    rows = store.labels.read().num_rows
    with pytest.raises(LabelError, match="'lava' is not in the taxonomy"):
        settle(store, [a, b], "lava", "rev")
    with pytest.raises(LabelError, match="no segment 'nope'"):
        settle(store, [a, "nope"], "ice", "rev")
    assert store.labels.read().num_rows == rows
    assert [d.segment_id for d in disagreements(read_events(store))] == [a]
    done = settle(store, [a], "ice", "rev", note="ben is right")
    events = read_events(store)
    assert disagreements(events) == []
    (mine,) = [r for r in events.to_pylist() if r["event_id"] == done.event_ids[0]]
    assert (mine["origin"], mine["author"], mine["note"]) == ("review", "rev", "ben is right")
