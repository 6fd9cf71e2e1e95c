"""A small generative model of labelled segments, fast enough for unit tests.

Each class is a terrain with its own load, friction, vibration frequency and motor current
offset; a segment is one stance of one foot of a wheel-leg robot sampled at 100 Hz, with the
channels every pipeline of terrainlog.models can use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from terrainlog.models.registry import make_pipeline, pipeline_names

CHANNELS = (
    "wrench/w.force.x",
    "wrench/w.force.z",
    "wrench/w.torque.y",
    "wheels/w.current",
    "wheels/w.angular_speed",
    "imu/linear_acceleration.x",
    "imu/linear_acceleration.z",
    "taxels/f.normal_0",
    "taxels/f.normal_1",
    "taxels/f.normal_2",
    "taxels/f.shear",
    "joints/f.velocity",
    "joints/f.current",
)
RATE_HZ = 100.0
LOAD_N = (40.0, 60.0, 80.0)
FRICTION = (0.2, 0.5, 0.8)
VIBRATION_HZ = (12.0, 22.0, 33.0)
CURRENT_A = (0.5, 1.0, 1.5)


def make_segments(
    per_class: int = 30, samples: int = 64, seed: int = 0, classes: int = 3
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.str_], npt.NDArray[np.int64]]:
    """X (segments, len(CHANNELS), samples), labels y ("t0", "t1", ...), groups (run ids:
    every class spread over four runs)."""
    rng = np.random.default_rng(seed)
    t = np.arange(samples) / RATE_HZ
    shape = np.sin(np.pi * np.arange(samples) / (samples - 1))
    xs, ys, runs = [], [], []
    for k in range(classes):
        for i in range(per_class):
            xs.append(_segment(k, t, shape, rng))
            ys.append(f"t{k}")
            runs.append(k * 10 + i % 4)
    return np.stack(xs), np.asarray(ys), np.asarray(runs)


def _segment(
    k: int, t: npt.NDArray[np.float64], shape: npt.NDArray[np.float64], rng: np.random.Generator
) -> npt.NDArray[np.float64]:
    n = len(t)
    noise = lambda scale: scale * rng.standard_normal(n)  # noqa: E731
    load = LOAD_N[k] * rng.uniform(0.9, 1.1)
    fz = load * shape + noise(1.0)
    fx = FRICTION[k] * fz + noise(1.0)
    buzz = np.sin(2 * np.pi * VIBRATION_HZ[k] * t + rng.uniform(0, 2 * np.pi))
    torque = 0.1 * fx + noise(0.05)
    omega = 2.0 + 0.3 * buzz + noise(0.05)
    share = np.array([0.5 - 0.1 * k, 0.3, 0.2 + 0.1 * k])
    taxels = [share[i] * fz + noise(0.3) + 0.5 * buzz for i in range(3)]
    rows = [
        fx,
        fz,
        torque,
        torque / 1.2 + CURRENT_A[k] + noise(0.05),
        omega,
        0.5 * buzz + noise(0.1),
        9.81 + 0.02 * fz + noise(0.1),
        *taxels,
        fx + noise(0.3),
        omega,
        CURRENT_A[k] + 0.01 * fz + noise(0.05),
    ]
    return np.stack(rows)


# Smaller than the defaults where the defaults only cost time on 120 segments.
CONTRASTIVE_FAST = {"n_iters": 20, "depth": 3, "hidden": 16, "output_dims": 32}
FAST: dict[str, dict[str, Any]] = {
    "minirocket": {"n_kernels": 500},
    "multirocket-hydra": {"n_groups": 16},
    "quant": {"n_estimators": 50},
    "alof-adaboost": {"n_estimators": 30},
    "rocket-fusion": {"n_kernels": 500},
    "sailr-cnn": {"max_epochs": 60},
    "sailr-cnn-all": {"max_epochs": 60},
    "sailr-cnn-control": {"max_epochs": 60},
    "resnet1d": {"max_epochs": 15, "width": 8},
    "spectral-cnn": {"n_models": 1, "max_epochs": 20},
    "rocket-spectral": {"n_kernels": 500, "max_epochs": 20},
    "contrastive-attributes": CONTRASTIVE_FAST,
    "contrastive-ts2vec": CONTRASTIVE_FAST,
    "contrastive-lstm-ae": CONTRASTIVE_FAST,
    "contrastive-rocket": CONTRASTIVE_FAST,
    "contrastive-pca": CONTRASTIVE_FAST,
    "contrastive-lda": CONTRASTIVE_FAST,
}

# numba compiles MultiRocket for about a minute in a fresh environment (then caches it), so
# the tests of multirocket-hydra are slow; every other pipeline runs in the default suite.
SLOW_PIPELINES = {"multirocket-hydra"}


def build(name: str, channel_names: tuple[str, ...] = CHANNELS, **params: Any) -> Any:
    """An unfitted registered pipeline with the FAST parameters."""
    return make_pipeline(name, channel_names, **{**FAST.get(name, {}), **params})


def pipeline_params(names: list[str] | None = None) -> list[Any]:
    """pytest parameters for the registered pipelines, the slow ones marked."""
    return [
        pytest.param(n, marks=pytest.mark.slow) if n in SLOW_PIPELINES else n
        for n in (names or pipeline_names())
    ]
