"""Augmentation of the learned pipelines' training segments (models/augment.py, the
`augment_*` parameters of every torch pipeline): gain, jitter, time warp and IMU axis
rotation, drawn from the pipeline's seed, applied in training only."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from segment_data import CHANNELS, make_segments

from terrainlog.models.augment import Augmentation, imu_triplets, tiled, time_warp
from terrainlog.models.declare import PIPELINES, get_tags, parameter_specs
from terrainlog.models.persist import load_model, save_model
from terrainlog.models.registry import make_pipeline

ROWS = (
    "imu/linear_acceleration.x",
    "imu/linear_acceleration.y",
    "imu/linear_acceleration.z",
    "imu/angular_velocity.x",
    "imu/angular_velocity.y",
    "imu/angular_velocity.z",
    "wheels/fl.current",
    "leg_accel/lf.x",
    "leg_accel/lf.y",
    "leg_accel/lf.z",
)
AUGMENT = ("augment_copies", "augment_gain", "augment_jitter", "augment_warp", "augment_rotate")


def _segments(n: int = 24, samples: int = 40, seed: int = 0) -> np.ndarray[Any, Any]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, len(ROWS), samples))
    x[:, 2] += 9.81
    return x


def test_imu_triplets_group_the_body_imu_and_each_leg() -> None:
    assert imu_triplets(ROWS) == [[(0, 1, 2), (3, 4, 5)], [(7, 8, 9)]]
    assert imu_triplets(ROWS[:2] + ROWS[3:]) == [[(2, 3, 4)], [(6, 7, 8)]]  # no accel z
    assert imu_triplets(("wheels/fl.current",)) == []


def test_copies_keep_shape_and_are_reproducible_with_a_seed() -> None:
    x = _segments()
    strong = Augmentation(copies=2, gain=0.1, jitter=0.1, warp=0.2, rotate=20.0)
    first = strong.expand(x, ROWS, seed=3)
    assert first.shape == (2 * len(x), len(ROWS), x.shape[2])
    np.testing.assert_array_equal(first, strong.expand(x, ROWS, seed=3))
    assert not np.allclose(first, strong.expand(x, ROWS, seed=4))
    assert not np.allclose(first[: len(x)], first[len(x) :])  # each copy drawn on its own
    labels = np.arange(len(x))
    assert (tiled(labels, 2) == np.concatenate([labels] * 3)).all()  # labels follow copies
    for off in (Augmentation(), Augmentation(copies=0, gain=0.5)):
        assert not off.active and off.expand(x, ROWS, seed=3).shape == (0, len(ROWS), 40)


def test_rotation_turns_accel_and_gyro_together_and_keeps_lengths() -> None:
    x = _segments()
    x[:, 3:6] = x[:, 0:3]  # gyro = accel: one rotation keeps them equal
    x[:, 7:10] = x[:, 0:3]  # the leg's accelerometer: its own rotation
    out = Augmentation(rotate=30.0).expand(x, ROWS, seed=1)
    np.testing.assert_allclose(out[:, 3:6], out[:, 0:3])
    assert not np.allclose(out[:, 7:10], out[:, 0:3])
    assert not np.allclose(out[:, 0:3], x[:, 0:3])
    for rows in ((0, 3), (7, 10)):
        norms = np.linalg.norm(x[:, rows[0] : rows[1]], axis=1)
        np.testing.assert_allclose(np.linalg.norm(out[:, rows[0] : rows[1]], axis=1), norms)
    np.testing.assert_array_equal(out[:, 6], x[:, 6])  # not an IMU row
    # the angle stays within the bound: 30 degrees at most between a vector and its turn
    a, b = x[:, 0:3].transpose(0, 2, 1).reshape(-1, 3), out[:, 0:3].transpose(0, 2, 1)
    cos = (a * b.reshape(-1, 3)).sum(1) / np.linalg.norm(a, axis=1) ** 2
    assert cos.min() >= np.cos(np.deg2rad(30.0)) - 1e-9


def test_gain_scales_each_row_within_its_bound_and_jitter_adds_noise_of_its_spread() -> None:
    x = _segments(n=200)
    out = Augmentation(gain=0.1).expand(x, ROWS, seed=2)
    ratio = out / x
    assert np.allclose(ratio, ratio[:, :, :1])  # one factor per segment and row
    assert ratio.min() >= 0.9 - 1e-12 and ratio.max() <= 1.1 + 1e-12 and ratio.std() > 0.03
    noisy = Augmentation(jitter=0.2).expand(x, ROWS, seed=2)
    spread = (noisy - x).std(axis=(0, 2)) / x.std(axis=(0, 2))
    np.testing.assert_allclose(spread, 0.2, rtol=0.05)


def test_time_warp_keeps_length_and_ends_and_bends_time() -> None:
    ramp = np.broadcast_to(np.linspace(0.0, 1.0, 50), (8, 2, 50)).copy()
    out = time_warp(ramp, 0.3, np.random.default_rng(0))
    assert out.shape == ramp.shape
    np.testing.assert_allclose(out[..., 0], 0.0)
    np.testing.assert_allclose(out[..., -1], 1.0)
    assert (np.diff(out, axis=2) > 0).all()  # monotone: time runs forward
    assert np.abs(out - ramp).max() > 0.01
    speed = np.diff(out, axis=2) / np.diff(ramp, axis=2)
    assert speed.min() > 0.5 and speed.max() < 1.6


def test_every_learned_pipeline_declares_the_augmentation() -> None:
    for spec in PIPELINES.values():
        cls = spec.estimator_class()
        if get_tags(cls)["learned"]:
            assert set(AUGMENT) <= set(parameter_specs(cls)), spec.name


FAST = {"max_epochs": 3, "patience": 2, "lr": 1e-3, "length": 32, "width": 8, "hidden": 16}
STRONG = {"augment_gain": 0.1, "augment_jitter": 0.05, "augment_warp": 0.1, "augment_rotate": 15}


def test_a_learned_pipeline_trains_on_copies_reproducibly_and_saves_the_choice(
    tmp_path: Path,
) -> None:
    x, y, groups = make_segments(per_class=12, seed=0)
    x_test, _, _ = make_segments(per_class=6, seed=3)

    def fitted(**params: Any) -> Any:
        return make_pipeline("sailr-cnn", CHANNELS, **FAST, **params).fit(x, y, groups)

    plain, augmented = fitted(), fitted(**STRONG)
    again = fitted(**STRONG)
    np.testing.assert_array_equal(augmented.predict_proba(x_test), again.predict_proba(x_test))
    assert not np.allclose(plain.predict_proba(x_test), augmented.predict_proba(x_test))
    assert list(augmented.classes_) == list(plain.classes_)
    # prediction does not augment: the same X gives the same probabilities every time
    np.testing.assert_array_equal(augmented.predict_proba(x_test), augmented.predict_proba(x_test))
    path = tmp_path / "model.safetensors"
    loaded = load_model(path, save_model(augmented, path))
    assert {k: loaded.get_params()[k] for k in STRONG} == STRONG
    np.testing.assert_allclose(loaded.predict_proba(x_test), augmented.predict_proba(x_test))


def test_bad_augmentation_values_are_refused() -> None:
    from terrainlog.models.declare import ParamError
    from terrainlog.models.registry import make_config

    with pytest.raises(ParamError, match="augment_warp must be below 1"):
        make_config("sailr-cnn", {"augment_warp": "1.5"})
    with pytest.raises(ParamError, match="augment_rotate must be not negative"):
        make_config("resnet1d", {"augment_rotate": "-5"})
