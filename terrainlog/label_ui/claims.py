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
  saved on it) before its pages may be sent there; a killed server's claims lapse by
  themselves;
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


def claims_folder(store_root: str | StorePath) -> StorePath:
    return store_location(store_root) / "ui" / "claims"


@dataclass(frozen=True)
class Claim:
    segment_id: str
    holder: str
    author: str
    expires: float

    def live(self, now: float) -> bool:
        return self.expires > now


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

    def take(self, segment_id: str, holder: str, author: str) -> Claim | None:
        """Claim `segment_id` for `holder`; None when another holder's claim is live (that
        claim is left as it is)."""
        if isinstance(self.folder, BucketPath):
            return self._take_remote(segment_id, holder, author)
        with self._locked():
            now = time.time()
            current = self._read(self._path(segment_id))
            if current is not None and current.live(now) and current.holder != holder:
                return None
            claim = Claim(segment_id, holder, author, now + self.lease_s)
            self._write(claim)
            return claim

    def holder_of(self, segment_id: str) -> Claim | None:
        claim = self._read(self._path(segment_id))
        return claim if claim is not None and claim.live(time.time()) else None

    def release(self, segment_id: str, holder: str, settle_s: float = SETTLE_S) -> None:
        """Let `holder`'s claim on `segment_id` lapse `settle_s` seconds from now (another
        holder's claim stays as it is); with 0, drop it at once."""
        if isinstance(self.folder, BucketPath):
            self._release_remote(segment_id, holder, settle_s)
            return
        with self._locked():
            current = self._read(self._path(segment_id))
            if current is None or current.holder != holder:
                return
            if settle_s > 0:
                self._write(Claim(segment_id, holder, current.author, time.time() + settle_s))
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

    def _take_remote(self, segment_id: str, holder: str, author: str) -> Claim | None:
        path = self._path(segment_id)
        assert isinstance(path, BucketPath)
        current, etag = _read_tagged(path)
        now = time.time()
        if current is not None and current.live(now) and current.holder != holder:
            return None
        claim = Claim(segment_id, holder, author, now + self.lease_s)
        body = json.dumps(claim.__dict__).encode()
        written = path.put(body, if_match=etag) if etag else path.put(body, if_absent=True)
        return claim if written is not None else None  # None: another server came first

    def _release_remote(self, segment_id: str, holder: str, settle_s: float) -> None:
        path = self._path(segment_id)
        assert isinstance(path, BucketPath)
        current, etag = _read_tagged(path)
        if current is None or etag is None or current.holder != holder:
            return
        if settle_s > 0:
            lapse = Claim(segment_id, holder, current.author, time.time() + settle_s)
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


def _parse(text: str) -> Claim | None:
    """The claim a claim file holds, or None when it is not one (nobody holds it)."""
    try:
        data = json.loads(text)
        return Claim(
            str(data["segment_id"]),
            str(data["holder"]),
            str(data.get("author", "")),
            float(data["expires"]),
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
