"""The travel channel as ingest now makes it (the distance summed span by span while the wheel
rows are resampled, the speed a span at a time from the distance) against `derive_travel` on
whole arrays, bit for bit: any span length, logs shorter than the smoothing kernel, gaps,
NaNs, reversals, linear and angular wheels."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from terrainlog.segment import ArraySignals, PatchSpec, SegmentationError
from terrainlog.segment.travel import TRAVEL_FIELDS, TravelDistance, derive_travel, travel_spans

F64 = npt.NDArray[np.float64]
FIELDS = ["l.current", "l.linear_speed", "r.linear_speed", "m.angular_speed"]
TWO = PatchSpec(length_m=0.3, speed_fields=("l.linear_speed", "r.linear_speed"))
THREE = PatchSpec(
    length_m=0.3,
    speed_fields=("r.linear_speed", "l.linear_speed"),
    angular_fields=("m.angular_speed",),
    wheel_radius_m=0.165,
)


def _wheels(n: int, seed: int) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Four wheel rows that stop, reverse and drop out; their validity, with a gap."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    base = 0.8 * np.sin(t / 3.0) + 0.05 * rng.normal(size=n)
    values = np.vstack([rng.normal(size=n), base, base * 1.1, base / 0.165])
    values[1, rng.integers(0, n, max(1, n // 50))] = np.nan
    values[2, : min(n, 3)] = 0.0  # standing still at the start
    valid = rng.random(n) > 0.01
    valid[n // 3 : n // 3 + 300] = False
    return values, valid


def _streamed(values: F64, valid: npt.NDArray[np.bool_], spec: PatchSpec, span: int) -> F64:
    travel = TravelDistance(spec, FIELDS, len(valid), 100.0)
    for c0 in range(0, len(valid), span):
        travel.add(c0, values[:, c0 : c0 + span], valid[c0 : c0 + span])
    return travel.distance


@pytest.mark.parametrize("n", [1, 2, 3, 50, 101, 102, 250, 20_011])
@pytest.mark.parametrize("spec", [TWO, THREE], ids=["two", "three"])
def test_streamed_distance_and_speed_equal_derive_travel(n: int, spec: PatchSpec) -> None:
    values, valid = _wheels(n, seed=n)
    signals = ArraySignals(100.0, n, 0, {"wheels": (FIELDS, values, valid)})
    fields, _units, whole, whole_valid = derive_travel(signals, spec)
    assert fields == TRAVEL_FIELDS
    for span in sorted({1, 7, 50, 51, 101, 6400, max(n, 1)}):
        distance = _streamed(values, valid, spec, span)
        assert distance.tobytes() == whole[0].tobytes(), span
        parts = list(travel_spans(distance, 100.0, span))
        assert [p[0] for p in parts] == list(range(0, n, span))
        got = np.concatenate([p[1] for p in parts], axis=1)
        assert got.tobytes() == whole.tobytes(), span
        assert np.array_equal(np.concatenate([p[2] for p in parts]), whole_valid)
    if n > 200:  # the log moves, and stands or drops out somewhere
        assert np.ptp(whole[1]) > 0 and (np.diff(whole[0]) == 0).any()


def test_a_missing_wheel_field_is_named() -> None:
    with pytest.raises(SegmentationError, match="'l.linear_speed'.*has: a, b"):
        TravelDistance(TWO, ["a", "b"], 10, 100.0)
