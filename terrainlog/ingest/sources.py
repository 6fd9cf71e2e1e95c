"""Finding the logs in the paths a user gives: which files make up one log."""

from __future__ import annotations

import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from terrainlog.errors import SourceError
from terrainlog.profiles import Profile
from terrainlog.safe_yaml import load_yaml

__all__ = ["SourceLog", "check_regular", "discover", "unmatched_files"]

SourceKind = Literal["csv", "ros1", "rosbag2", "mcap"]
MAX_METADATA_BYTES = 16 << 20  # a rosbag2 metadata.yaml lists files; more is not one


@dataclass(frozen=True)
class SourceLog:
    """One log to ingest: a run of CSV files, a ROS 1 bag, a rosbag2 folder or an MCAP file."""

    name: str
    kind: SourceKind
    path: Path  # the run's folder (csv), the bag, the rosbag2 folder or the MCAP file
    roles: dict[str, Path] = field(default_factory=dict)  # csv: file role -> file
    groups: dict[str, str] = field(default_factory=dict)  # csv: named groups of the file names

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
    if _special(meta) is not None or not meta.exists():  # never read: prepare names it
        return sorted(p for p in folder.iterdir() if not p.is_dir())
    try:
        with meta.open("rb") as f:
            text = f.read(MAX_METADATA_BYTES + 1)
        if len(text) > MAX_METADATA_BYTES:
            raise ValueError("too large for a metadata.yaml")
        info = load_yaml(text.decode())["rosbag2_bagfile_information"]  # no alias bombs
        names = [Path(str(n)).name for n in info["relative_file_paths"]]
    except (OSError, ValueError, KeyError, TypeError):  # the reader says what is wrong
        return sorted(p for p in folder.iterdir() if p.is_file())
    listed = [folder / n for n in names if (folder / n).is_file()]
    if len(listed) != len(names):  # a file is missing: let the reader say which
        return sorted(p for p in folder.iterdir() if p.is_file())
    return [meta, *sorted(listed)]


def _bag_kind(path: Path) -> SourceKind | None:
    if path.is_dir():  # a metadata.yaml of any kind (a FIFO too) makes a rosbag2 folder
        return "rosbag2" if _is_entry(path / "metadata.yaml") else None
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
                if (p.is_dir() and _is_entry(p / "metadata.yaml"))
                or (
                    (p.is_file() or _is_entry(p))
                    and p.suffix in (".bag", ".mcap")
                    and not _is_entry(p.parent / "metadata.yaml")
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


def _match_role(profile: Profile, name: str) -> tuple[str, dict[str, str]] | None:
    """The role of a file name and the values of its pattern's named groups; `run` is the
    file's stem where the pattern has no run group."""
    for role, spec in profile.csv_files.items():
        m = spec.pattern.fullmatch(name)
        if m:
            groups = {k: v or "" for k, v in m.groupdict().items()}
            return role, {**groups, "run": spec.run_of(name, groups)}
    return None


def _run_key(groups: dict[str, str]) -> tuple[tuple[str, str], ...]:
    """Files of one log agree on every named group: the run and the metadata groups."""
    return tuple(sorted(groups.items()))


def _candidates(path: Path, profile: Profile) -> list[Path]:
    if path.is_dir():  # special files too (FIFOs, devices, links to them): named, not skipped
        return sorted(p for p in path.rglob("*.csv") if p.is_file() or _is_entry(p))
    given = _match_role(profile, path.name)
    if given is None:
        patterns = ", ".join(s.pattern.pattern for s in profile.csv_files.values())
        raise SourceError(path, f"file name matches none of the profile's patterns ({patterns})")
    return [
        p
        for p in sorted(path.parent.glob("*.csv"))
        if (m := _match_role(profile, p.name))
        and _run_key(m[1]) == _run_key(given[1])
        and (p == path or p.is_file() or _is_entry(p))  # a FIFO beside it: named by prepare
    ]


def _is_entry(path: Path) -> bool:
    """Something other than a folder at `path` (a FIFO, a device, a link to anything): a
    file a run may name, which `check_regular` then refuses by name before it is read."""
    try:
        return not path.is_dir() and (path.is_symlink() or path.exists())
    except OSError:
        return True


def _log_name(folder: Path, groups: dict[str, str], profile: Profile) -> str:
    """FOLDER/RUN, or FOLDER/V1_V2_RUN with the other groups' values in pattern order;
    FOLDER/STEM for a pattern without a run group (the stem is the run)."""
    spec = next(iter(profile.csv_files.values()))
    order = [g for g in spec.pattern.groupindex if g in groups]
    if "run" not in order:
        return f"{folder.name}/{groups['run']}"
    if order == ["run"]:
        return f"{folder.name}/{groups['run']}"
    return f"{folder.name}/{'_'.join(groups[g] for g in order)}"


def _discover_csv(paths: list[Path], profile: Profile) -> list[SourceLog]:
    found: dict[tuple[Path, tuple[tuple[str, str], ...]], dict[str, Path]] = {}
    values: dict[tuple[Path, tuple[tuple[str, str], ...]], dict[str, str]] = {}
    folders: dict[Path, Path] = {}  # each folder resolved once, not once per file
    for path in paths:
        if not path.exists():
            raise SourceError(path, "no such file or folder")
        matched = 0
        for file in _candidates(path, profile):
            hit = _match_role(profile, file.name)
            if hit is None:
                continue
            role, groups = hit
            folder = folders.get(file.parent) or folders.setdefault(
                file.parent, file.parent.resolve()
            )
            key = (folder, _run_key(groups))
            found.setdefault(key, {})[role] = (
                file.resolve()
                if file.is_symlink() and file.exists() and _special(file) is None
                else folder / file.name  # a special file or broken link: named as it lies
            )
            values[key] = groups
            matched += 1
        if path.is_dir() and matched == 0:
            raise SourceError(path, "no CSV file in it matches the profile's file patterns")
    return [
        SourceLog(
            name=_log_name(folder, values[(folder, k)], profile),
            kind="csv",
            path=folder,
            roles=roles,
            groups=values[(folder, k)],
        )
        for (folder, k), roles in sorted(found.items())
    ]


def unmatched_files(paths: list[Path], profile: Profile) -> list[Path]:
    """CSV files inside the given folders whose names match none of a CSV profile's
    patterns: ingest skips them, and says so, so that no file goes missing unnoticed."""
    if profile.format != "csv":
        return []
    return [
        file
        for path in paths
        if path.is_dir()
        for file in _candidates(path, profile)
        if _match_role(profile, file.name) is None
    ]


SPECIAL_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))
_SPECIAL_PARTS = frozenset(root.parts for root in SPECIAL_ROOTS)  # ("/", "proc"), ...


def _special(path: Path) -> str | None:
    """Why a path given as a log is no regular file (reading it could block forever)."""
    try:
        real = path.resolve()
    except (OSError, RuntimeError):  # a loop of links
        return "a link that resolves to nothing (a loop of links?)"
    if real.parts[:2] in _SPECIAL_PARTS:  # the path is one of them or lies in one
        return f"lies in {real.parts[0]}{real.parts[1]} (resolves to {real}), not a log file"
    if path.is_dir():
        return None
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return None  # a missing file: the reader names it
    except OSError as exc:
        return f"cannot be looked at: {exc.strerror or exc}"
    if stat.S_ISREG(mode):
        return None
    kinds = {stat.S_ISFIFO: "a FIFO", stat.S_ISCHR: "a device", stat.S_ISBLK: "a device"}
    kind = next((k for test, k in kinds.items() if test(mode)), "a special file")
    return f"{kind}, not a regular file; terrainlog reads only regular files"


def check_regular(paths: list[Path]) -> None:
    """SourceError naming the first path that is a FIFO, a device, under /proc, /sys or /dev,
    or a link to one of those: what must not be opened (it could block or never end)."""
    for path in paths:
        if path.exists() or path.is_symlink():
            problem = _special(path)
            if problem is not None:
                raise SourceError(path, problem)


def discover(paths: list[Path], profile: Profile) -> list[SourceLog]:
    """The logs in `paths`, found the way the profile's format says; SourceError if none.
    Only regular files are read: a FIFO, a device or anything under /proc, /sys or /dev is
    refused by name before any byte is read."""
    check_regular(paths)
    logs = _discover_csv(paths, profile) if profile.format == "csv" else _discover_bags(paths)
    return logs


def run_key(name: str) -> str:
    """A log name usable in a file name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
