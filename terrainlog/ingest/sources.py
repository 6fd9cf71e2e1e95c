"""Finding the logs in the paths a user gives: which files make up one log."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from terrainlog.errors import SourceError
from terrainlog.profiles import Profile

__all__ = ["SourceLog", "discover"]

SourceKind = Literal["csv", "ros1", "rosbag2", "mcap"]


@dataclass(frozen=True)
class SourceLog:
    """One log to ingest: a run of CSV files, a ROS 1 bag, a rosbag2 folder or an MCAP file."""

    name: str
    kind: SourceKind
    path: Path  # the run's folder (csv), the bag, the rosbag2 folder or the MCAP file
    roles: dict[str, Path] = field(default_factory=dict)  # csv: file role -> file

    def files(self) -> list[Path]:
        """Every file whose bytes make up the log, in a stable order."""
        if self.kind == "csv":
            return [self.roles[r] for r in sorted(self.roles)]
        if self.kind == "rosbag2":
            return _rosbag2_files(self.path)
        return [self.path]


def _rosbag2_files(folder: Path) -> list[Path]:
    """metadata.yaml and the storage files it lists; every file when it cannot say.

    Files that metadata.yaml does not name (notes, leftovers of a reindex) are not part of the
    bag, so they neither change its log id nor travel into the store.
    """
    meta = folder / "metadata.yaml"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        names = [Path(str(n)).name for n in info["relative_file_paths"]]
    except (OSError, yaml.YAMLError, KeyError, TypeError):  # the reader will say what is wrong
        return sorted(p for p in folder.iterdir() if p.is_file())
    listed = [folder / n for n in names if (folder / n).is_file()]
    if len(listed) != len(names):  # a file is missing: let the reader say which
        return sorted(p for p in folder.iterdir() if p.is_file())
    return [meta, *sorted(listed)]


def _bag_kind(path: Path) -> SourceKind | None:
    if path.is_dir():
        return "rosbag2" if (path / "metadata.yaml").is_file() else None
    if path.suffix == ".bag":
        return "ros1"
    if path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return "rosbag2"
    if path.suffix == ".mcap":
        return "mcap"
    return None


def _discover_bags(paths: list[Path]) -> list[SourceLog]:
    found: dict[Path, SourceLog] = {}
    for path in paths:
        if not path.exists():
            raise SourceError(path, "no such file or folder")
        kind = _bag_kind(path)
        if kind is None and path.is_dir():
            inner = sorted(
                p
                for p in path.rglob("*")
                if (p.is_dir() and (p / "metadata.yaml").is_file())
                or (
                    p.is_file()
                    and p.suffix in (".bag", ".mcap")
                    and not (p.parent / "metadata.yaml").is_file()
                )
            )
            if not inner:
                raise SourceError(path, "no ROS 1 bag, rosbag2 folder or MCAP file inside")
            found.update({log.path: log for log in _discover_bags(inner)})
            continue
        if kind is None and path.suffix == ".db3":
            raise SourceError(
                path,
                "a rosbag2 storage file without metadata.yaml beside it; "
                "`ros2 bag reindex` on its folder writes one",
            )
        if kind is None:
            raise SourceError(
                path,
                "not a bag: expected a .bag or .mcap file or a rosbag2 "
                "folder with metadata.yaml (this profile reads bags)",
            )
        where = path.parent if kind == "rosbag2" and path.is_file() else path
        found[where] = SourceLog(
            name=where.stem if where.is_file() else where.name, kind=kind, path=where
        )
    return sorted(found.values(), key=lambda log: str(log.path))


def _match_role(profile: Profile, name: str) -> tuple[str, str] | None:
    for role, spec in profile.csv_files.items():
        m = spec.pattern.fullmatch(name)
        if m:
            return role, m.group("run")
    return None


def _discover_csv(paths: list[Path], profile: Profile) -> list[SourceLog]:
    groups: dict[tuple[Path, str], dict[str, Path]] = {}
    for path in paths:
        if not path.exists():
            raise SourceError(path, "no such file or folder")
        if path.is_dir():
            candidates = sorted(p for p in path.rglob("*.csv") if p.is_file())
        else:
            given = _match_role(profile, path.name)
            if given is None:
                patterns = ", ".join(s.pattern.pattern for s in profile.csv_files.values())
                raise SourceError(
                    path, f"file name matches none of the profile's patterns ({patterns})"
                )
            candidates = [
                p
                for p in sorted(path.parent.glob("*.csv"))
                if (m := _match_role(profile, p.name)) and m[1] == given[1]
            ]
        matched = 0
        for file in candidates:
            hit = _match_role(profile, file.name)
            if hit is None:
                continue
            role, run_id = hit
            groups.setdefault((file.parent.resolve(), run_id), {})[role] = file.resolve()
            matched += 1
        if path.is_dir() and matched == 0:
            raise SourceError(path, "no CSV file in it matches the profile's file patterns")
    logs = []
    for (folder, run_id), roles in sorted(groups.items()):
        name = f"{folder.name}/{run_id}"
        logs.append(SourceLog(name=name, kind="csv", path=folder, roles=roles))
    return logs


def discover(paths: list[Path], profile: Profile) -> list[SourceLog]:
    """The logs in `paths`, found the way the profile's format says; SourceError if none."""
    logs = _discover_csv(paths, profile) if profile.format == "csv" else _discover_bags(paths)
    return logs


def run_key(name: str) -> str:
    """A log name usable in a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
