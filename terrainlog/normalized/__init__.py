"""The normalised MCAP format: one file per log, channels as blocks on a common clock.

Its names are imported when first used: an ingest writes files (writer.py) and never loads
the reader, its caches or rosbags' typestore."""

from __future__ import annotations

from typing import TYPE_CHECKING

from terrainlog._lazy import lazy_attributes

if TYPE_CHECKING:
    from terrainlog.normalized.reader import ChannelInfo, NormalizedLog, Samples
    from terrainlog.normalized.writer import ChannelLayout, NormalizedWriter

__all__ = ["ChannelInfo", "ChannelLayout", "NormalizedLog", "NormalizedWriter", "Samples"]

__getattr__ = lazy_attributes(
    __name__,
    {
        "ChannelInfo": "reader",
        "NormalizedLog": "reader",
        "Samples": "reader",
        "ChannelLayout": "writer",
        "NormalizedWriter": "writer",
    },
)
