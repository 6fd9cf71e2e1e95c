"""Clock-sample arrays of one log, as segmentations read them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from terrainlog.segment.spec import ContactSpec, PatchSpec, SegmentSpec

__all__ = ["ArraySignals", "needed_channels"]

F64 = npt.NDArray[np.float64]
B = npt.NDArray[np.bool_]


def needed_channels(spec: SegmentSpec) -> set[str]:
    if isinstance(spec, PatchSpec):
        return {"gnss" if spec.source == "gnss" else "wheels"}
    if isinstance(spec, ContactSpec):
        return {spec.channel}
    return set()


@dataclass
class ArraySignals:
    """Whole channels in memory: (fields, samples) values and a validity mask each."""

    rate_hz: float
    sample_count: int
    clock_start_ns: int
    channels: dict[str, tuple[list[str], F64, B]] = field(default_factory=dict)

    def fields(self, channel: str) -> list[str]:
        return list(self.channels[channel][0]) if channel in self.channels else []

    def get(self, channel: str, name: str) -> tuple[F64, B]:
        names, values, valid = self.channels[channel]
        return values[names.index(name)], valid
