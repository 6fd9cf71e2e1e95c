"""The segments' source labels, counted for all segments at once, are what a count per
segment gives: the most common label (the first of equals), its share, None where most
samples are unlabelled."""

from __future__ import annotations

import numpy as np

from terrainlog.segment.run import _labels


def _one_by_one(
    start: int, end: int, codes: np.ndarray, names: list[str]
) -> tuple[str | None, float | None]:
    part = np.nan_to_num(codes[start:end], nan=-1.0).astype(np.int64) + 1
    counts = np.bincount(part, minlength=len(names) + 1)
    best = int(np.argmax(counts))
    if best == 0:
        return None, None
    return names[best - 1], float(counts[best] / max(end - start, 1))


def test_all_at_once_matches_one_by_one() -> None:
    rng = np.random.default_rng(7)
    names = ["asphalt", "ice", "snow"]
    codes = rng.choice([-1.0, 0.0, 1.0, 2.0, np.nan], size=5_000, p=[0.3, 0.3, 0.2, 0.1, 0.1])
    codes[1000:1400] = 1.0  # a run of one label, and ties between two below
    codes[2000:2010] = [0.0, 2.0] * 5
    starts = rng.integers(0, 4_900, size=400)
    ends = starts + rng.integers(0, 300, size=400)  # overlapping, some empty
    ends = np.minimum(ends, 5_000)
    intervals = np.stack([starts, ends], axis=1).astype(np.int64)
    intervals = np.vstack([intervals, [[1000, 1400], [2000, 2010], [3000, 3000]]])
    got = _labels(intervals, codes, names, None)
    want = [_one_by_one(int(s), int(e), codes, names) for s, e in intervals.tolist()]
    assert got == want
    assert got[-3] == ("ice", 1.0)
    assert got[-2] == ("asphalt", 0.5)  # a tie: the first label
    assert got[-1] == (None, None)  # no samples


def test_without_codes_every_segment_takes_the_terrain() -> None:
    intervals = np.array([[0, 10], [5, 20]], dtype=np.int64)
    assert _labels(intervals, None, [], "snow") == [("snow", 1.0), ("snow", 1.0)]
    assert _labels(intervals, None, [], None) == [(None, None), (None, None)]
    assert _labels(np.empty((0, 2), np.int64), np.zeros(3), ["ice"], None) == []
