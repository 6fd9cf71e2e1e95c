"""Cleaning, resampling and the series builder without log-long temporaries (issue 12, memory
flat in log size) against the whole-array code they replaced, kept here as the reference:
problems placed on the chunk boundaries, the same clean times, rows, warnings and resampled
bits; spilled timestamps read back as they were appended."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from terrainlog.errors import SourceError
from terrainlog.ingest.resample import Clock, Resampler
from terrainlog.ingest.series import RawSeries, SeriesBuilder
from terrainlog.ingest.timestamps import CHUNK, CleanSeries, clean
from terrainlog.profiles import TimestampPolicy

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]


def _old_clean(t: I64, values: F64) -> tuple[I64, I64, int, int, int]:
    """The repairs of the old `clean` (whole arrays): times, rows, and the counts its
    warnings gave (NaN rows, reordered samples, duplicates)."""
    rows = np.arange(len(t), dtype=np.int64)
    bad = ~np.isfinite(values).all(axis=1)
    rows, t = rows[~bad], t[~bad]
    earlier = int((np.diff(t) < 0).sum())
    if earlier:
        order = np.argsort(t, kind="stable")
        rows, t = rows[order], t[order]
    dup = np.flatnonzero(np.diff(t) == 0) + 1
    keep = np.ones(len(t), dtype=bool)
    keep[dup] = False
    return t[keep], rows[keep], int(bad.sum()), earlier, dup.size


def _messy(n: int) -> tuple[I64, F64]:
    """10 ms steps with NaN rows, swaps and duplicates on and beside the chunk boundaries."""
    t = np.arange(n, dtype=np.int64) * 10_000_000
    values = np.arange(2 * n, dtype=np.float64).reshape(n, 2)
    for b in range(CHUNK, n - 2, CHUNK):
        t[b], t[b - 1] = t[b - 1], t[b]  # a swap across the boundary
        t[b + 1] = t[b + 2]  # a duplicate right after it
        values[b - 2, 1] = np.nan
    t[3] = t[2]  # a duplicate in the first chunk
    return t, values


@pytest.mark.parametrize("n", [5, CHUNK, CHUNK + 1, 3 * CHUNK + 5])
def test_chunked_clean_repairs_as_the_whole_array_code(n: int) -> None:
    t, values = _messy(n)
    raw = RawSeries("imu", ["a", "b"], ["1", "1"], t, values, "imu.csv")
    out = clean(raw, TimestampPolicy(), "imu.csv")
    old_t, old_rows, nans, earlier, dups = _old_clean(t, values)
    assert np.array_equal(out.t_ns, old_t) and np.array_equal(out.rows, old_rows)
    assert np.array_equal(out.values(0, len(old_t)), values[old_rows])
    text = " ".join(out.warnings)
    assert (f"{nans} sample" in text) == bool(nans)
    assert (f"{earlier} samples are earlier" in text) == bool(earlier)
    assert f"{dups} duplicate" in text
    assert bool(nans and earlier) == (n > CHUNK + 2)  # the boundaries' problems were there


def test_an_untouched_series_holds_no_row_index() -> None:
    t = np.arange(3 * CHUNK, dtype=np.int64) * 10_000_000
    raw = RawSeries("imu", ["a"], ["1"], t, np.ones((len(t), 1)), "imu.csv")
    out = clean(raw, TimestampPolicy(), "imu.csv")
    assert out.kept is None and out.t_ns is t and out.warnings == []
    assert np.array_equal(out.rows, np.arange(len(t)))


def test_a_jump_past_the_first_chunk_is_found_and_named() -> None:
    t = np.arange(2 * CHUNK, dtype=np.int64) * 10_000_000
    t[CHUNK + 10 :] += 90 * 10**9  # 90 s forward
    t[-5:] -= 10**12  # and far back near the end
    raw = RawSeries("imu", ["a"], ["1"], t, np.ones((len(t), 1)), "imu.csv")
    with pytest.raises(SourceError, match=f"clock jumps back by .* at sample {2 * CHUNK - 5}"):
        clean(raw, TimestampPolicy(), "imu.csv")
    t[-5:] += 10**12
    with pytest.raises(SourceError, match=f"forward by 90.010000 s at sample {CHUNK + 10}"):
        clean(raw, TimestampPolicy(), "imu.csv")
    marked = clean(raw, dataclasses.replace(TimestampPolicy(), clock_jump="mark"), "imu.csv")
    assert "1 jump(s) marked as gaps" in marked.warnings[0]


def _old_block(series: CleanSeries, clock: Clock, max_gap_ns: float, i0: int, i1: int) -> F64:
    """The old resampler's values: float offsets searched, gaps from their float steps."""
    t = (series.t_ns - clock.start_ns).astype(np.float64)
    gap_after = np.diff(t) > max_gap_ns
    tk = clock.offsets_ns(i0, i1)
    n = len(t)
    left = np.searchsorted(t, tk, side="right") - 1
    inside = (left >= 0) & (tk <= t[-1])
    on_sample = inside & (tk == t[np.clip(left, 0, n - 1)])
    valid = inside & ~(gap_after[np.clip(left, 0, n - 2)] & ~on_sample)
    out = np.full((series.raw.values.shape[1], len(tk)), np.nan)
    j = left[valid]
    vals = np.asarray(series.raw.values)[series.rows]
    t0, jr = t[j], np.minimum(j + 1, n - 1)
    span = t[jr] - t0
    span[span <= 0] = 1.0
    out[:, valid] = (vals[j] + (vals[jr] - vals[j]) * ((tk[valid] - t0) / span)[:, None]).T
    return out


def test_resampling_in_integer_ns_gives_the_float_search_bits() -> None:
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.integers(9_000_000, 11_000_000, 5000)) + 1_700_000_000 * 10**9
    t[2000:] += 400_000_000  # a gap
    values = rng.normal(size=(len(t), 3))
    series = clean(RawSeries("imu", list("abc"), ["1"] * 3, t, values, "f"), TimestampPolicy(), "f")
    clock = Clock(int(t[0]) - 3_000_000, 100.0, 5200)
    resampler = Resampler(series, clock, 50_000_000)
    for i0, i1 in [(0, 100), (100, 2600), (2600, 5200)]:
        got, valid = resampler.block(i0, i1)
        old = _old_block(series, clock, 50_000_000, i0, i1)
        assert np.array_equal(got, old, equal_nan=True)
        assert np.array_equal(valid.astype(bool), np.isfinite(old[0]))
    assert resampler.gaps_ns == [(int(t[1999]), int(t[2000]))]


@pytest.mark.parametrize("limit", [1 << 30, 4096])
def test_spilled_timestamps_read_back_as_appended(tmp_path: Path, limit: int) -> None:
    rng = np.random.default_rng(1)
    builder = SeriesBuilder("imu", ["a"], ["1"], "f", tmp_path / "imu.f64", memory_limit=limit)
    parts = [np.sort(rng.integers(0, 10**15, int(rng.integers(1, 900)))) for _ in range(30)]
    for part in parts:
        builder.extend(part, rng.normal(size=(len(part), 1)))
    series = builder.finish()
    assert np.array_equal(series.t_ns, np.concatenate(parts)) and series.t_ns.dtype == np.int64
    assert len(series.values) == len(series.t_ns)
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if limit > 4096 else ["imu.f64"])
