"""The normalised MCAP format: one file per log, channels as blocks on a common clock."""

from terrainlog.normalized.reader import ChannelInfo, NormalizedLog, Samples
from terrainlog.normalized.writer import ChannelLayout, NormalizedWriter

__all__ = ["ChannelInfo", "ChannelLayout", "NormalizedLog", "NormalizedWriter", "Samples"]
