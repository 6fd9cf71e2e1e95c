"""Checking X: segments as (n_segments, n_channels, n_samples), or flattened 2D.

Every estimator of terrainlog accepts X shaped (segments, channels, samples), with one row
per name in its `channel_names`, and also the same data flattened channel-major to
(segments, channels * samples): `channel_names` gives the number of channels, so the shape
follows. The flat form lets scikit-learn's estimator checks (which make 2D data) run on the
whole pipelines.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from sklearn.utils import check_array  # type: ignore[import-untyped,unused-ignore]

__all__ = ["F64", "as_segments", "check_n_features", "shaped_segments"]

F64 = npt.NDArray[np.float64]


def as_segments(X: object, n_channels: int, who: str) -> F64:
    """X as a finite float64 array (segments, channels, samples), or a ValueError saying why."""
    array: F64 = check_array(
        X, allow_nd=True, dtype=np.float64, ensure_all_finite=True, estimator=who
    )
    return shaped_segments(array, n_channels, who)


def shaped_segments(array: F64, n_channels: int, who: str) -> F64:
    """A float array as (segments, channels, samples): a 2D X reshaped by its channel count;
    a ValueError naming the estimator for any other shape."""
    if array.ndim == 2:
        if array.shape[1] % n_channels:
            raise ValueError(
                f"{who}: X has {array.shape[1]} features, which is not a multiple of its "
                f"{n_channels} channel_names; pass X as (segments, channels, samples)"
            )
        return array.reshape(array.shape[0], n_channels, -1)
    if array.ndim != 3:
        raise ValueError(f"{who}: X must be (segments, channels, samples), got shape {array.shape}")
    if array.shape[1] != n_channels:
        raise ValueError(
            f"{who}: X has {array.shape[1]} channel rows, but channel_names names {n_channels}"
        )
    if array.shape[2] == 0:
        raise ValueError(f"{who}: X has segments of 0 samples")
    return array


def check_n_features(segments: F64, n_features_in: int, who: str) -> None:
    """The flattened size of X matches what the estimator was fitted on."""
    size = segments.shape[1] * segments.shape[2]
    if size != n_features_in:
        raise ValueError(
            f"X has {size} features, but {who} is expecting {n_features_in} features as "
            f"input ({segments.shape[1]} channels x {segments.shape[2]} samples given)"
        )
