"""The four statistical moments of SherpaTT's equations 11 to 14, over samples, NaN-aware.

Mean, variance (1/N), skewness and kurtosis (Pearson's, not the excess: a normal signal
reads 3), the biased estimators of `scipy.stats.skew(bias=True)` and
`scipy.stats.kurtosis(fisher=False, bias=True)`. Samples that are NaN (a ratio whose
denominator was too small) are left out; skewness and kurtosis of a signal that does not vary
are undefined and come out NaN, as does every moment of a signal with no finite sample.
"""

from __future__ import annotations

import warnings

import numpy as np

from terrainlog.features.segments import F64

__all__ = ["MOMENTS", "moments"]

MOMENTS = ("mean", "var", "skew", "kurt")


def moments(signals: F64) -> F64:
    """(..., samples) -> (..., 4): mean, variance, skewness and kurtosis of each signal."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN signals give NaN, silently
        mean = np.nanmean(signals, axis=-1)
        centred = signals - mean[..., None]
        m2 = np.nanmean(centred**2, axis=-1)
        m3 = np.nanmean(centred**3, axis=-1)
        m4 = np.nanmean(centred**4, axis=-1)
        scale = np.nanmax(np.abs(signals), axis=-1)
    flat = ~(m2 > (1e-12 * scale) ** 2)  # no variation beyond rounding (or no data)
    safe = np.where(flat, 1.0, m2)
    skew = np.where(flat, np.nan, m3 / safe**1.5)
    kurt = np.where(flat, np.nan, m4 / safe**2)
    out: F64 = np.stack([mean, m2, skew, kurt], axis=-1)
    return out
