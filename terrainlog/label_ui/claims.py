"""Short claims on segments, shared by every labelling server on a store.

A page that shows a segment claims it, so that no other page (of this server or of another
`terrainlog label` on the same store) is sent there meanwhile. A claim is one small JSON
file, `<store>/ui/claims/<segment_id>.json`:

    {"segment_id": "…", "holder": "<server>/<page>", "author": "ann", "expires": 1765…}

- written atomically (a temporary file renamed over it) while holding the claims lock,
  an flock on `<store>/ui/claims/.lock` held for a few file operations only (never the
  store's writer lock, which a label commit holds);
- a lease: `LEASE_S` seconds, renewed by its server while the page shows the segment,
  released when the page moves on or disconnects, but left to linger `SETTLE_S` seconds
  more, so that every other server has polled the labels table (and seen a label just
  saved on it) before its pages may be sent there; a claim released after its page
  labelled the segment lingers a whole lease instead, marked with the label's time
  (`labelled_at`), and keeps other servers' pages away until their queue has read that
  label (a poll can take longer than `SETTLE_S` on a loaded machine or on S3: the soak
  saw 10 s); a killed server's claims lapse by themselves;
- on an S3 store the claims are objects under `<store>/ui/claims/` in the bucket, shared by
  servers on any machine; instead of the lock, each change is one conditional PUT (or
  DELETE) on the ETag the change was decided on (If-Match; If-None-Match for a new claim),
  so that of two servers taking one segment at once exactly one wins;
- advisory: claims steer the queue (each page is sent to segments nobody holds); they
  never stop a label from being saved, and the labels table stays the only record of work.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from terrainlog.label_ui.watch import ACTIVITY
from terrainlog.store.files import BucketPath, StorePath, read_small, store_location

__all__ = ["LEASE_S", "SETTLE_S", "Claim", "ClaimBook", "claim_problems", "claims_folder"]

CLAIM_LIMIT = 1 << 16  # bytes: a claim is a line of JSON

LEASE_S = 30.0
SETTLE_S = 5.0  # many label-table polls (every 0.25 s), even on a loaded machine
TIME_SLACK_S = 1e-3  # label times round-trip through the table in microseconds


def claims_folder(store_root: str | StorePath) -> StorePath:
    return store_location(store_root) / "ui" / "claims"


@dataclass(frozen=True)
class Claim:
    segment_id: str
    holder: str
    author: str
    expires: float
    labelled_at: float = 0.0  # the time of the label made under it (0: none)

    def live(self, now: float) -> bool:
        return self.expires > now

    def seen_by(self, label_time: float | None) -> bool:
        """True when a server whose queue has `label_time` for the segment has read the
        label this claim lingers for (so the claim need not keep it away)."""
        return (
            bool(self.labelled_at)
            and label_time is not None
            and (label_time >= self.labelled_at - TIME_SLACK_S)
        )


class ClaimBook:
    """The claims of one store, as one server takes, renews and releases them."""

    def __init__(self, store_root: str | StorePath, lease_s: float = LEASE_S) -> None:
        self.folder = claims_folder(store_root)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.lease_s = lease_s
        self._mutex = threading.Lock()

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        assert isinstance(self.folder, Path)
        with self._mutex, (self.folder / ".lock").open("a") as handle:
            with ACTIVITY.busy("waiting for the claims lock"):
                fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def _path(self, segment_id: str) -> StorePath:
        if "/" in segment_id or "\0" in segment_id or segment_id in ("", ".", ".."):
            raise ValueError(f"segment id {segment_id[:40]!r} cannot name a claim file")
        return self.folder / f"{segment_id}.json"

    def _read(self, path: StorePath) -> Claim | None:
        try:
            claim = _parse(read_small(path, CLAIM_LIMIT).decode())
        except (OSError, UnicodeDecodeError, ValueError):
            return None  # gone meanwhile (or not a regular file: never followed)
        return claim if claim is not None and path.name == f"{claim.segment_id}.json" else None

    def _write(self, claim: Claim) -> None:
        path = self._path(claim.segment_id)
        assert isinstance(path, Path)
        temporary = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}")
        with temporary.open("w") as handle:  # no fsync: a claim lost in a crash just lapses
            json.dump(claim.__dict__, handle)
        temporary.replace(path)

    def take(
        self, segment_id: str, holder: str, author: str, label_time: float | None = None
    ) -> Claim | None:
        """Claim `segment_id` for `holder`; None when another holder's claim is live (that
        claim is left as it is), unless it only lingers for a label this server has read:
        `label_time`, the time of the segment's latest label in the caller's queue."""
        if isinstance(self.folder, BucketPath):
            return self._take_remote(segment_id, holder, author, label_time)
        with self._locked():
            now = time.time()
            current = self._read(self._path(segment_id))
            if _keeps_away(current, holder, now, label_time):
                return None
            claim = Claim(segment_id, holder, author, now + self.lease_s)
            self._write(claim)
            return claim

    def holder_of(self, segment_id: str) -> Claim | None:
        claim = self._read(self._path(segment_id))
        return claim if claim is not None and claim.live(time.time()) else None

    def release(
        self,
        segment_id: str,
        holder: str,
        settle_s: float = SETTLE_S,
        labelled_at: float = 0.0,
    ) -> None:
        """Let `holder`'s claim on `segment_id` lapse `settle_s` seconds from now (another
        holder's claim stays as it is); with 0, drop it at once. With `labelled_at` (the
        time of a label the page made on it), it lingers a whole lease instead, marked
        with that time, keeping other servers away until their queue has read the label
        (a poll of the labels table can take longer than `settle_s` on a loaded machine
        or an S3 store)."""
        linger = max(settle_s, self.lease_s) if labelled_at and settle_s > 0 else settle_s
        if isinstance(self.folder, BucketPath):
            self._release_remote(segment_id, holder, linger, labelled_at)
            return
        with self._locked():
            current = self._read(self._path(segment_id))
            if current is None or current.holder != holder:
                return
            if linger > 0:
                lapse = Claim(segment_id, holder, current.author, time.time() + linger, labelled_at)
                self._write(lapse)
            else:
                with contextlib.suppress(FileNotFoundError):
                    self._path(segment_id).unlink()

    def renew(self, held: Iterable[tuple[str, str, str]]) -> set[str]:
        """Extend the leases of (segment, holder, author) claims this server holds; the
        segments another holder has a live claim on (taken while this lease had lapsed)."""
        lost = set()
        for segment_id, holder, author in held:
            if self.take(segment_id, holder, author) is None:
                lost.add(segment_id)
        return lost

    def others(self, holder: str) -> dict[str, Claim]:
        """Live claims of every holder but `holder`, by segment."""
        now = time.time()
        found: dict[str, Claim] = {}
        for path in self.folder.glob("*.json"):
            claim = self._read(path)
            if claim is not None and claim.live(now) and claim.holder != holder:
                found[claim.segment_id] = claim
        return found

    def sweep(self) -> int:
        """Remove lapsed claims; how many."""
        if isinstance(self.folder, BucketPath):
            return self._sweep_remote(self.folder)
        removed = 0
        with self._locked():
            now = time.time()
            for path in self.folder.glob("*.json"):
                claim = self._read(path)
                if claim is None or not claim.live(now):
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
                        removed += 1
        return removed

    # -- an S3 store's claims: conditional requests instead of the lock

    def _take_remote(
        self, segment_id: str, holder: str, author: str, label_time: float | None
    ) -> Claim | None:
        path = self._path(segment_id)
        assert isinstance(path, BucketPath)
        current, etag = _read_tagged(path)
        now = time.time()
        if _keeps_away(current, holder, now, label_time):
            return None
        claim = Claim(segment_id, holder, author, now + self.lease_s)
        body = json.dumps(claim.__dict__).encode()
        written = path.put(body, if_match=etag) if etag else path.put(body, if_absent=True)
        return claim if written is not None else None  # None: another server came first

    def _release_remote(
        self, segment_id: str, holder: str, settle_s: float, labelled_at: float
    ) -> None:
        path = self._path(segment_id)
        assert isinstance(path, BucketPath)
        current, etag = _read_tagged(path)
        if current is None or etag is None or current.holder != holder:
            return
        if settle_s > 0:
            lapse = Claim(segment_id, holder, current.author, time.time() + settle_s, labelled_at)
            path.put(json.dumps(lapse.__dict__).encode(), if_match=etag)
        else:
            path.unlink(missing_ok=True, if_match=etag)

    def _sweep_remote(self, folder: BucketPath) -> int:
        removed = 0
        now = time.time()
        for path in list(folder.glob("*.json")):
            claim, etag = _read_tagged(path)
            if etag is not None and (claim is None or not claim.live(now)):
                path.unlink(missing_ok=True, if_match=etag)
                removed += 1
        return removed


def claim_problems(store_root: StorePath) -> list[tuple[StorePath, str]]:
    """(entry, problem) of everything under ui/claims/ that is not a claim file (for
    `store verify`): junk, a claim under another segment's name, a link or a folder. The
    lock file and a writer's temporary file (`.<name>.<pid>.<thread>`) are the UI's own."""
    folder = claims_folder(store_root)
    found: list[tuple[StorePath, str]] = []
    entries: list[StorePath] = list(folder.iterdir()) if folder.is_dir() else []
    for path in sorted(entries, key=str):
        if path.name == ".lock" or (path.name.startswith(".") and ".json." in path.name):
            continue
        if isinstance(path, Path) and (path.is_symlink() or not path.is_file()):
            found.append((path, "not a regular file"))
            continue
        try:
            claim = _parse(read_small(path, CLAIM_LIMIT).decode())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            found.append((path, f"does not read ({exc})"))
            continue
        if claim is None:
            found.append((path, "not a claim (segment_id, holder, expires)"))
        elif path.name != f"{claim.segment_id}.json":
            found.append((path, f"a claim on segment {claim.segment_id[:40]!r} under another name"))
    return found


def _keeps_away(current: Claim | None, holder: str, now: float, label_time: float | None) -> bool:
    """Whether `current` keeps `holder` off its segment: live, another's, and not merely
    lingering for a label the taker's queue has read."""
    if current is None or not current.live(now) or current.holder == holder:
        return False
    return not current.seen_by(label_time)


def _parse(text: str) -> Claim | None:
    """The claim a claim file holds, or None when it is not one (nobody holds it)."""
    try:
        data = json.loads(text)
        return Claim(
            str(data["segment_id"]),
            str(data["holder"]),
            str(data.get("author", "")),
            float(data["expires"]),
            float(data.get("labelled_at", 0.0)),
        )
    except (ValueError, KeyError, TypeError):
        return None


def _read_tagged(path: BucketPath) -> tuple[Claim | None, str | None]:
    """An S3 claim and the ETag of the object it was read from (None, None: no object)."""
    try:
        body, etag = path.read_tagged()
    except FileNotFoundError:
        return None, None
    try:
        return _parse(body.decode()), etag
    except UnicodeDecodeError:
        return None, etag
