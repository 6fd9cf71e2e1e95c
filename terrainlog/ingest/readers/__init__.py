"""Source readers: CSV files, ROS 1 bags, rosbag2 folders (sqlite3, mcap) and MCAP files."""

from __future__ import annotations

from pathlib import Path

from terrainlog.ingest.readers.base import ReadResult
from terrainlog.ingest.readers.csv import read_csv_log
from terrainlog.ingest.sources import SourceLog
from terrainlog.profiles import Profile

__all__ = ["ReadResult", "read_log"]


def read_log(log: SourceLog, profile: Profile, spill_dir: Path) -> ReadResult:
    """Read one source log into raw channel series, with the reader its kind needs."""
    if log.kind == "csv":
        return read_csv_log(log, profile, spill_dir)
    # Imported for the first bag: rosbags' readers are not needed to ingest CSV files.
    from terrainlog.ingest.readers.bag import read_bag_log

    return read_bag_log(log, profile, spill_dir)
