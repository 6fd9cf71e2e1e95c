"""What every source reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field

from terrainlog.ingest.series import RawSeries

__all__ = ["ReadResult"]


@dataclass
class ReadResult:
    """Raw channel series of one log, the warnings raised reading it, and its terrain."""

    series: list[RawSeries] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    terrain: str | None = None
    origins: dict[str, list[str]] = field(default_factory=dict)  # channel -> topics or files
