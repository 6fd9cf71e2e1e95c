"""The common clock: linear interpolation, gaps never crossed, spans respected."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from terrainlog.ingest.resample import Clock, Resampler, choose_clock
from terrainlog.ingest.series import RawSeries
from terrainlog.ingest.timestamps import CleanSeries

NS = 1_000_000_000


def clean_series(t_s: np.ndarray, values: np.ndarray, categorical: bool = False) -> CleanSeries:
    t = np.round(np.asarray(t_s) * NS).astype(np.int64)
    raw = RawSeries(
        "wheels",
        ["left.current"],
        ["A"],
        t,
        np.asarray(values, float).reshape(-1, 1),
        "pro.csv",
        categorical=categorical,
    )
    return CleanSeries(raw, t, np.arange(len(t), dtype=np.int64))


def test_clock_runs_at_the_fastest_channel_and_spans_all() -> None:
    fast = clean_series(np.arange(0, 2, 0.01), np.zeros(200))
    slow = clean_series(np.arange(0.5, 3.0, 0.25), np.zeros(10))
    clock = choose_clock([slow, fast], None)
    assert clock.rate_hz == 100.0
    assert clock.start_ns == 0
    assert clock.count == 276  # 0 .. 2.75 s inclusive


def test_linear_signal_is_reproduced_exactly_between_samples() -> None:
    t = np.arange(0, 5, 0.15)
    s = clean_series(t, 2.0 * t + 1.0)
    clock = Clock(0, 100.0, int(t[-1] * 100) + 1)
    r = Resampler(s, clock, max_gap_ns=1.0 * NS)
    values, valid = r.block(0, clock.count)
    tk = np.arange(clock.count) / 100.0
    assert valid.all()
    np.testing.assert_allclose(values[0], 2.0 * tk + 1.0, atol=1e-9)
    assert r.method == "linear"


def test_gaps_are_marked_invalid_and_not_interpolated() -> None:
    t = np.array([0.0, 0.1, 0.2, 1.2, 1.3])
    s = clean_series(t, np.array([0.0, 1.0, 2.0, 12.0, 13.0]))
    clock = Clock(0, 100.0, 131)
    r = Resampler(s, clock, max_gap_ns=0.5 * NS)
    values, valid = r.block(0, clock.count)
    tk = np.arange(131) / 100.0
    inside_gap = (tk > 0.2 + 1e-9) & (tk < 1.2 - 1e-9)
    np.testing.assert_array_equal(valid.astype(bool), ~inside_gap)
    assert np.isnan(values[0, inside_gap]).all()
    assert r.gaps_ns == [(int(0.2 * NS), int(1.2 * NS))]


def test_samples_outside_the_span_are_invalid() -> None:
    s = clean_series(np.array([0.5, 0.6, 0.7]), np.array([1.0, 2.0, 3.0]))
    r = Resampler(s, Clock(0, 10.0, 11), max_gap_ns=NS)
    values, valid = r.block(0, 11)
    np.testing.assert_array_equal(np.flatnonzero(valid), [5, 6, 7])
    np.testing.assert_allclose(values[0, 5:8], [1.0, 2.0, 3.0])


def test_categorical_channels_hold_the_previous_value() -> None:
    s = clean_series(np.array([0.0, 0.15, 0.30]), np.array([0.0, 1.0, 2.0]), categorical=True)
    r = Resampler(s, Clock(0, 100.0, 31), max_gap_ns=NS)
    values, valid = r.block(0, 31)
    assert r.method == "previous"
    assert valid.all()
    np.testing.assert_array_equal(values[0, [0, 14, 15, 29, 30]], [0.0, 0.0, 1.0, 1.0, 2.0])


def test_blocks_agree_with_one_big_read() -> None:
    t = np.sort(np.random.default_rng(1).uniform(0, 10, 300))
    s = clean_series(t, np.sin(t))
    clock = choose_clock([s], 50.0)
    whole, whole_valid = Resampler(s, clock, 0.3 * NS).block(0, clock.count)
    r = Resampler(s, clock, 0.3 * NS)
    parts = [r.block(i, min(i + 50, clock.count)) for i in range(0, clock.count, 50)]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts], axis=1), whole)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), whole_valid)
    assert r.valid_count == int(whole_valid.sum())


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.floats(0.001, 0.4), min_size=2, max_size=60),
    slope=st.floats(-5, 5),
    rate=st.sampled_from([10.0, 50.0, 100.0, 200.0]),
)
def test_property_valid_samples_lie_between_close_neighbours(
    steps: list[float], slope: float, rate: float
) -> None:
    t = np.cumsum([0.0, *steps])
    s = clean_series(t, slope * t)
    clock = choose_clock([s], rate)
    max_gap = 0.2 * NS
    values, valid = Resampler(s, clock, max_gap).block(0, clock.count)
    tk = clock.offsets_ns(0, clock.count)
    ts = s.t_ns.astype(float)
    for k in range(clock.count):
        j = np.searchsorted(ts, tk[k], side="right") - 1
        exact = j >= 0 and tk[k] == ts[j]
        between = 0 <= j < len(ts) - 1 and ts[j + 1] - ts[j] <= max_gap
        assert bool(valid[k]) == (exact or between)
    np.testing.assert_allclose(
        values[0, valid.astype(bool)], slope * tk[valid.astype(bool)] / NS, atol=1e-6
    )
