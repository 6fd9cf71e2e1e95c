"""Spilled series values read back exactly, whatever the indexing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terrainlog.ingest.series import SeriesBuilder, SpilledValues


def test_spilled_values_index_like_an_array(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    data = rng.normal(size=(5000, 3))
    b = SeriesBuilder(
        "imu",
        ["a", "b", "c"],
        ["1"] * 3,
        "t",
        tmp_path / "s.f64",
        chunk_rows=100,
        memory_limit=1024,
    )
    for i, row in enumerate(data):
        b.append(i, list(row))
    values = b.finish().values
    assert isinstance(values, SpilledValues) and values.shape == (5000, 3)
    np.testing.assert_array_equal(values[10:20], data[10:20])
    np.testing.assert_array_equal(values[::7], data[::7])
    np.testing.assert_array_equal(values[4990:9999], data[4990:])
    picks = np.array([4000, 3, 3, 17, 2500])
    np.testing.assert_array_equal(values[picks], data[picks])
    np.testing.assert_array_equal(values[picks, 1:], data[picks, 1:])
    np.testing.assert_array_equal(np.asarray(values), data)


def test_unit_scale_and_offset_apply_to_appended_rows(tmp_path: Path) -> None:
    b = SeriesBuilder(
        "imu",
        ["a", "b"],
        ["m/s^2", "1"],
        "t",
        tmp_path / "s.f64",
        scale=np.array([9.80665, 1.0]),
        offset=np.array([0.0, -1.0]),
    )
    b.append(0, [1.0, 1.0])
    b.append(1, [2.0, 3.0])
    np.testing.assert_allclose(b.finish().values, [[9.80665, 0.0], [19.6133, 2.0]])
