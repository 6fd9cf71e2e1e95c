"""How long a table's old versions stay readable, and the removal of the log files past it.

Every commit leaves a file in `_delta_log/`, and deltalake lists that folder on every load
and every commit: a table of 10^4 commits makes each append several times dearer than one of
10^2 (`bench/append_history.py`). So the log is cut, by `store/maintenance.py` after each
checkpoint, to what the versions still readable need:

- the **window**: every version committed within the retention (`Settings.retention_hours`)
  and the one that was newest when the window began (a reader may have loaded it then);
  from the newest checkpoint at or before that version on, nothing is removed;
- every **pinned** version (a dataset version, a retrain record or a model event names it:
  `maintenance.pinned_versions`): it gets a checkpoint of its own (`create_checkpoint` on
  a handle at that version), so it reads from that one file however much of the log around
  it is gone; its commit file is kept too (`store log`, the journal's tags).

The rest of the log before the window is removed, after the table's expiry mark
(`_terrainlog_expired`: `{"before": H, "pinned": [...]}`, written first, never moved back)
says so. deltalake's own `cleanup_metadata` is not used: it removes every log file before the
newest checkpoint older than the cutoff, pinned or not, and a pinned dataset would no longer
load. The damage checks read the mark: commits before `before` may be gone (not a fault),
pinned versions' checkpoints must be there; a read of a version that expired is one clear
error, never a silent older table.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from terrainlog.errors import StoreError
from terrainlog.store.files import StorePath, read_small

__all__ = ["EXPIRED", "Expired", "LogFile", "expire_log", "list_log", "read_expired", "window"]

EXPIRED = "_terrainlog_expired"
# The clock the window is measured by, against the log files' modification times: time.time,
# but for a benchmark that simulates days of commits in minutes (bench/append_history.py).
clock: Callable[[], float] = time.time
_LOG_FILE = re.compile(r"^(\d{20})\.(json|checkpoint\.parquet|crc)$")


@dataclass(frozen=True)
class Expired:
    """What the expiry mark says: commits before `before` may be gone, except `pinned`."""

    before: int
    pinned: frozenset[int]

    def readable(self, version: int) -> bool:
        return version >= self.before or version in self.pinned


@dataclass(frozen=True)
class LogFile:
    version: int
    kind: str  # json, checkpoint.parquet, crc
    path: StorePath
    mtime_ns: int


def read_expired(table: StorePath) -> Expired | None:
    """The table's expiry mark (None: nothing expired, or a mark the store did not write,
    which the damage checks then meet as missing commits)."""
    try:
        raw = json.loads(read_small(table / EXPIRED, 1 << 20))
        before, pinned = raw["before"], raw["pinned"]
        if not isinstance(before, int) or before < 0 or not isinstance(pinned, list):
            return None
        if not all(isinstance(p, int) and 0 <= p < before for p in pinned):
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return Expired(before, frozenset(pinned))


def check_readable(table: StorePath, version: int) -> None:
    """Raise a clear error where `version` of the table has expired."""
    expired = read_expired(table)
    if expired is not None and not expired.readable(version):
        raise StoreError(
            f"{table}: version {version} is no longer kept (versions before {expired.before} "
            "expired: a version stays readable for $TERRAINLOG_RETENTION_HOURS after it was "
            "replaced, and for ever where a dataset version or retrain record pins it)"
        )


def list_log(table: StorePath) -> list[LogFile]:
    """The log's commit, checkpoint and crc files (one listing), oldest first."""
    try:
        found: list[StorePath] = list((table / "_delta_log").iterdir())
    except OSError:
        return []
    files = []
    for path in found:
        match = _LOG_FILE.match(path.name)
        if match is None:
            continue
        try:
            mtime = path.stat().st_mtime_ns
        except OSError:
            continue
        files.append(LogFile(int(match[1]), match[2], path, mtime))
    return sorted(files, key=lambda f: (f.version, f.kind))


def window(
    files: list[LogFile], hours: float, now: float | None = None
) -> tuple[int | None, int | None]:
    """(the oldest version still readable by the retention, the newest checkpoint at or
    before it: where the log must stay whole from). (None, None) without a commit."""
    commits = {f.version: f.mtime_ns for f in files if f.kind == "json"}
    if not commits:
        return None, None
    cutoff = ((clock() if now is None else now) - hours * 3600) * 1e9
    older = [v for v, mtime in commits.items() if mtime <= cutoff]
    start = max(older) if older else min(commits)  # newest when the window began
    checkpoints = [f.version for f in files if f.kind == "checkpoint.parquet"]
    horizon = max((c for c in checkpoints if c <= start), default=None)
    return start, horizon


def expire_log(table: StorePath, files: list[LogFile], horizon: int, pinned: Iterable[int]) -> int:
    """Remove the log files before `horizon` other than the pinned versions' (their
    checkpoints must exist already), after writing the expiry mark; returns how many went."""
    from terrainlog.store.damage import _put

    previous = read_expired(table)
    keep = {p for p in pinned if p < horizon}
    if previous is not None:
        keep |= {p for p in previous.pinned if p < horizon}
        horizon = max(horizon, previous.before)
    doomed = [f for f in files if f.version < horizon and f.version not in keep]
    if not doomed and previous is not None and previous.before == horizon:
        return 0
    body = {"before": horizon, "pinned": sorted(keep)}
    _put(table, EXPIRED, json.dumps(body).encode())
    if read_expired(table) != Expired(horizon, frozenset(keep)):
        raise StoreError(f"{table / EXPIRED}: the expiry mark was not written; nothing removed")
    removed = 0
    for f in doomed:
        try:
            f.path.unlink(missing_ok=True)
            removed += 1
        except OSError:
            continue  # the next run tries again
    return removed
