"""Exports of stored logs for other tools: `foxglove` (an MCAP file that Foxglove shows well).

The stored normalised files are never changed by an export: it reads them and writes a new
file, so the store's content addresses stay what they were.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from terrainlog._lazy import lazy_attributes

if TYPE_CHECKING:
    from terrainlog.export.foxglove import ExportResult, export_foxglove, write_foxglove

__all__ = ["ExportResult", "export_foxglove", "write_foxglove"]

__getattr__ = lazy_attributes(
    __name__,
    {"ExportResult": "foxglove", "export_foxglove": "foxglove", "write_foxglove": "foxglove"},
)
