"""Expected calibration error and reliability tables of top-label confidences.

A segment's confidence is the probability its pipeline gives the predicted class. With B
equal-width bins of [0, 1] (bin b holds the confidences in [b/B, (b+1)/B), the last one
also 1.0), the expected calibration error is

    ECE = sum over bins b of  (n_b / N) * | accuracy_b - mean confidence_b |

where n_b is the number of segments in bin b, N of all, accuracy_b the share of bin b's
segments predicted right and mean confidence_b their mean confidence; empty bins add 0.
A calibrated pipeline has ECE near 0: of the segments given about 0.8, about 80 % are
right. `BINS` (10) is what train and report use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["BINS", "ReliabilityBin", "expected_calibration_error", "reliability"]

BINS = 10


@dataclass(frozen=True)
class ReliabilityBin:
    low: float
    high: float
    count: int
    confidence: float  # mean confidence of the bin's segments (nan: empty)
    accuracy: float  # share of them right (nan: empty)


def _checked(
    confidence: npt.ArrayLike, correct: npt.ArrayLike, bins: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    c = np.asarray(confidence, dtype=np.float64).ravel()
    r = np.asarray(correct, dtype=np.float64).ravel()
    if len(c) != len(r):
        raise ValueError(f"{len(c)} confidences for {len(r)} outcomes")
    if bins < 1:
        raise ValueError(f"bins {bins}: need at least 1")
    if len(c) and (not np.all(np.isfinite(c)) or c.min() < 0 or c.max() > 1):
        raise ValueError("confidences must be finite and in [0, 1]")
    return c, r


def reliability(
    confidence: npt.ArrayLike, correct: npt.ArrayLike, bins: int = BINS
) -> list[ReliabilityBin]:
    """The reliability table: per equal-width bin, its segments, mean confidence and
    accuracy."""
    c, r = _checked(confidence, correct, bins)
    which = np.minimum((c * bins).astype(np.int64), bins - 1)
    out = []
    for b in range(bins):
        inside = which == b
        n = int(inside.sum())
        out.append(
            ReliabilityBin(
                b / bins,
                (b + 1) / bins,
                n,
                float(c[inside].mean()) if n else float("nan"),
                float(r[inside].mean()) if n else float("nan"),
            )
        )
    return out


def expected_calibration_error(
    confidence: npt.ArrayLike, correct: npt.ArrayLike, bins: int = BINS
) -> float:
    """ECE over `bins` equal-width bins (see the module); 0.0 for no segments."""
    table = reliability(confidence, correct, bins)
    total = sum(b.count for b in table)
    if total == 0:
        return 0.0
    return float(sum(b.count / total * abs(b.accuracy - b.confidence) for b in table if b.count))
