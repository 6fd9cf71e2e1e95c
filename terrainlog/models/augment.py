"""Augmentation of training segments for the learned (torch) pipelines.

`Augmentation(copies, gain, jitter, warp, rotate).expand(segments, channel_names, seed)`
gives `copies` altered copies of each training segment, in X's own units (before a
network's standardisation, spectra or resampling see them), which the learned pipelines
train on beside the originals (`LearnedClassifier`: `augment_*` parameters). Nothing is
altered at prediction. Each alteration is drawn per copy of a segment, from a generator
seeded by the pipeline's seed, so a fit is reproducible:

- `rotate` (degrees): every IMU triplet (a body IMU's `linear_acceleration.x/y/z` and
  `angular_velocity.x/y/z`, turned by one rotation, as a sensor mounted at another angle
  would see both; each `leg_accel/NAME.x/y/z` by its own) is rotated about a random axis
  by an angle drawn uniformly from [-rotate, rotate];
- `gain`: every row multiplied by a factor drawn uniformly from [1 - gain, 1 + gain] (a
  sensor's gain error);
- `warp`: time warped, the segment read at positions whose speed varies smoothly between
  1 - warp and 1 + warp (a cubic through four random knots), stretched to span the whole
  segment again, so its length and its ends are kept;
- `jitter`: Gaussian noise added, its spread `jitter` times the row's spread over the
  training segments.

They are applied in that order. With `copies` 0, or every strength 0, the training
segments are used as they are (the default).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64

__all__ = ["Augmentation", "imu_triplets", "rotation_matrices", "tiled", "time_warp"]

_AXES = ("x", "y", "z")
_BODY_IMU = ("imu/linear_acceleration", "imu/angular_velocity")
_LEG = re.compile(r"leg_accel/[A-Za-z0-9_\-]+")


def imu_triplets(channel_names: tuple[str, ...] | list[str]) -> list[list[tuple[int, int, int]]]:
    """The rows of each IMU's axis triplets, grouped by sensor: one group for the body IMU
    (its accelerometer and gyro triplets, whichever are present), one per leg
    accelerometer. Only complete x, y, z triplets count."""
    position = {name: i for i, name in enumerate(channel_names)}

    def triplet(prefix: str) -> tuple[int, int, int] | None:
        rows = [position.get(f"{prefix}.{axis}") for axis in _AXES]
        if any(r is None for r in rows):
            return None
        a, b, c = (int(r) for r in rows if r is not None)
        return a, b, c

    sensors: list[list[tuple[int, int, int]]] = []
    body = [t for t in (triplet(p) for p in _BODY_IMU) if t is not None]
    if body:
        sensors.append(body)
    legs = sorted({name.rsplit(".", 1)[0] for name in channel_names if _LEG.match(name)})
    for prefix in legs:
        found = triplet(prefix)
        if found is not None:
            sensors.append([found])
    return sensors


def rotation_matrices(n: int, max_degrees: float, rng: np.random.Generator) -> F64:
    """`n` rotation matrices (n, 3, 3), each about a uniformly random axis by an angle drawn
    uniformly from [-max_degrees, max_degrees] (Rodrigues' formula)."""
    axis = rng.normal(size=(n, 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    angle = np.deg2rad(rng.uniform(-max_degrees, max_degrees, size=n))
    k = np.zeros((n, 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -axis[:, 2], axis[:, 1]
    k[:, 1, 0], k[:, 1, 2] = axis[:, 2], -axis[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -axis[:, 1], axis[:, 0]
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    sin, cos = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    out: F64 = eye + sin * k + (1.0 - cos) * (k @ k)
    return out


def time_warp(segments: F64, strength: float, rng: np.random.Generator) -> F64:
    """Each segment read at smoothly warped times (local speed within 1 +- `strength`), the
    warp stretched to run from the first sample to the last; rows linearly interpolated."""
    n, _, samples = segments.shape
    if samples < 3 or strength <= 0:
        return segments.copy()
    knots = rng.uniform(-strength, strength, size=(n, 4))
    t = np.linspace(0.0, 1.0, samples)
    # the cubic through the four knots at 0, 1/3, 2/3, 1 (Lagrange form), per segment
    nodes = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    basis = np.ones((4, samples))
    for j in range(4):
        for m in range(4):
            if m != j:
                basis[j] *= (t - nodes[m]) / (nodes[j] - nodes[m])
    speed = np.clip(1.0 + knots @ basis, 1.0 - strength, 1.0 + strength)
    travelled = np.concatenate([np.zeros((n, 1)), np.cumsum(speed[:, 1:], axis=1)], axis=1)
    position = travelled / travelled[:, -1:] * (samples - 1)
    left = np.clip(np.floor(position).astype(np.intp), 0, samples - 2)
    weight = (position - left)[:, None, :]
    left3 = np.broadcast_to(left[:, None, :], segments.shape)
    lower = np.take_along_axis(segments, left3, axis=2)
    upper = np.take_along_axis(segments, left3 + 1, axis=2)
    out: F64 = lower * (1.0 - weight) + upper * weight
    return out


@dataclass(frozen=True)
class Augmentation:
    """How many altered copies of each training segment, and how strongly each is altered
    (see the module); `active` is false when nothing would change."""

    copies: int = 1
    gain: float = 0.0
    jitter: float = 0.0
    warp: float = 0.0
    rotate: float = 0.0

    @property
    def active(self) -> bool:
        return self.copies > 0 and any(
            v > 0 for v in (self.gain, self.jitter, self.warp, self.rotate)
        )

    def expand(self, segments: F64, channel_names: tuple[str, ...] | list[str], seed: int) -> F64:
        """The altered copies, (copies * segments, rows, samples): copy c of segment i at
        c * len(segments) + i. Empty (0 rows) when not `active`."""
        _, rows, samples = segments.shape
        if not self.active:
            return np.zeros((0, rows, samples))
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xA06]))
        spread = segments.std(axis=(0, 2))
        copies = np.concatenate([segments] * self.copies, axis=0).astype(np.float64)
        total = len(copies)
        if self.rotate > 0:
            for sensor in imu_triplets(channel_names):
                turn = rotation_matrices(total, self.rotate, rng)
                for rows3 in sensor:
                    index = list(rows3)
                    copies[:, index, :] = np.einsum("nij,njt->nit", turn, copies[:, index, :])
        if self.gain > 0:
            copies *= rng.uniform(1.0 - self.gain, 1.0 + self.gain, size=(total, rows, 1))
        if self.warp > 0:
            copies = time_warp(copies, self.warp, rng)
        if self.jitter > 0:
            noise = rng.normal(size=copies.shape) * (self.jitter * spread)[None, :, None]
            copies += noise
        out: F64 = copies
        return out


def tiled(values: npt.NDArray[np.generic], copies: int) -> npt.NDArray[np.generic]:
    """`values` (one per segment) repeated for the originals and `copies` altered copies."""
    out: npt.NDArray[np.generic] = np.concatenate([values] * (copies + 1), axis=0)
    return out
