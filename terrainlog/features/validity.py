"""SherpaTT's validity indices of features (seed 002, section 3.2, equations 15 to 17).

WB = m * SSW / SSB per feature, with m the number of classes, SSW the sum of squares within
the classes and SSB the sum of squares between them: lower is better (a feature that does not
separate the classes at all has SSB = 0 and WB = inf). PC = |Pearson r| of the feature
against the class index (classes numbered in sorted order): higher is better, 0 for a
constant feature.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64

__all__ = ["pc_index", "wb_index"]


def _codes(y: npt.ArrayLike) -> tuple[npt.NDArray[np.intp], int]:
    classes, codes = np.unique(np.asarray(y), return_inverse=True)
    return codes.reshape(-1), len(classes)


def wb_index(features: F64, y: npt.ArrayLike) -> F64:
    """m * SSW / SSB of every column of features (samples, features); lower is better."""
    codes, m = _codes(y)
    overall = features.mean(axis=0)
    ssw = np.zeros(features.shape[1])
    ssb = np.zeros(features.shape[1])
    for k in range(m):
        members = features[codes == k]
        centroid = members.mean(axis=0)
        ssw += ((members - centroid) ** 2).sum(axis=0)
        ssb += len(members) * (centroid - overall) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = np.where(ssb > 0, m * ssw / np.where(ssb > 0, ssb, 1.0), np.inf)
    out: F64 = wb
    return out


def pc_index(features: F64, y: npt.ArrayLike) -> F64:
    """|Pearson r| of every column against the class index; higher is better."""
    codes, _m = _codes(y)
    target = codes - codes.mean()
    centred = features - features.mean(axis=0)
    norms = np.sqrt((centred**2).sum(axis=0) * (target**2).sum())
    dots = np.abs(target @ centred)
    out: F64 = np.where(norms > 0, dots / np.where(norms > 0, norms, 1.0), 0.0)
    return out
