"""How fast predictions follow a change of terrain within a run.

For one run's segments in time order, a change is a segment whose true class differs from
the one before it. Its switch delay is the number of segments, counted from that first
segment of the new terrain, before the prediction first equals the new class: 0 when the
first segment of the new terrain is already predicted so, 2 when the third is. A change
whose new terrain ends (or the run ends) before any of its segments is predicted right has
no delay (None: never switched).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["Switch", "switch_delays"]


@dataclass(frozen=True)
class Switch:
    position: int  # the first segment of the new terrain, in the sequence
    before: int  # class codes
    after: int
    length: int  # segments of the new terrain until the next change or the end
    delay: int | None  # segments until the prediction follows; None: it never did

    def as_json(self) -> dict[str, Any]:
        return {
            "position": self.position,
            "before": self.before,
            "after": self.after,
            "length": self.length,
            "delay": self.delay,
        }


def switch_delays(true: npt.ArrayLike, predicted: npt.ArrayLike) -> list[Switch]:
    """Every change of true class in the sequence with its switch delay (see the module)."""
    t = np.asarray(true, dtype=np.int64)
    p = np.asarray(predicted, dtype=np.int64)
    if t.shape != p.shape or t.ndim != 1:
        raise ValueError(f"true {t.shape} and predicted {p.shape}: expected two equal 1D arrays")
    starts = np.flatnonzero(t[1:] != t[:-1]) + 1
    ends = [*starts[1:].tolist(), len(t)] if len(starts) else []
    out = []
    for start, end in zip(starts.tolist(), ends, strict=True):
        hits = np.flatnonzero(p[start:end] == t[start])
        out.append(
            Switch(
                int(start),
                int(t[start - 1]),
                int(t[start]),
                int(end - start),
                int(hits[0]) if len(hits) else None,
            )
        )
    return out
