"""One retrain at a time per store: `retrain.lock`, an flock held for the whole retrain.

The kernel drops an flock when its process dies, however it dies, so a killed retrain never
leaves the lock stuck. The holder writes its pid, host, start time and what it runs into the
file; a second retrain waits up to `wait` seconds (0: not at all) and then gives up with a
`RetrainBusyError` naming the holder. `models promote` and `models rollback` take the same lock, so
a manual change never interleaves with a retrain's decision.

On an S3 store the lock is the lease object `retrain.lock` in the bucket (files.Lease: its
holder renews it; a killed holder's lease lapses after $TERRAINLOG_S3_LEASE_S, 30 s), shared
by every machine on the store.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.store.files import BucketPath, Lease, StorePath

__all__ = ["LOCK_NAME", "RetrainBusyError", "holder_of", "retrain_lock"]

LOCK_NAME = "retrain.lock"
_POLL_S = 0.1


class RetrainBusyError(TerrainlogError):
    """Another process holds the store's retrain lock."""


def holder_of(root: StorePath) -> dict[str, Any]:
    """What the lock file says about its holder (empty when it says nothing readable)."""
    if isinstance(root, BucketPath):
        found = Lease(root / LOCK_NAME, "").holder()
        return found[0] if found is not None else {}
    try:
        text = (Path(root) / LOCK_NAME).read_text()
        holder = json.loads(text) if text.strip() else {}
    except (OSError, ValueError):
        return {}
    return holder if isinstance(holder, dict) else {}


def _busy(root: StorePath, what: str, wait: float) -> RetrainBusyError:
    holder = holder_of(root)
    who = (
        f"pid {holder.get('pid')} on {holder.get('host')} ({holder.get('what')}, since "
        f"{holder.get('since')})"
        if holder
        else "another process"
    )
    waited = f" after waiting {wait:g} s" if wait > 0 else ""
    return RetrainBusyError(
        f"{root}: cannot {what}: {who} holds {root / LOCK_NAME}{waited}; "
        "one retrain runs at a time per store (give --wait SECONDS to wait for it)"
    )


@contextmanager
def retrain_lock(root: StorePath, what: str, *, wait: float = 0.0) -> Iterator[None]:
    """Hold the store's retrain lock for the block, waiting up to `wait` seconds for it."""
    if isinstance(root, BucketPath):
        with _lease(root, what, wait):
            yield
        return
    path = Path(root) / LOCK_NAME
    handle = path.open("a+")
    try:
        deadline = time.monotonic() + max(wait, 0.0)
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise _busy(root, what, wait) from None
                time.sleep(_POLL_S)
        _write_holder(handle, what)
        try:
            yield
        finally:
            handle.truncate(0)
            handle.flush()
            fcntl.flock(handle, fcntl.LOCK_UN)
    finally:
        handle.close()


@contextmanager
def _lease(root: BucketPath, what: str, wait: float) -> Iterator[None]:
    lease = Lease(root / LOCK_NAME, what)
    if not lease.acquire(wait=max(wait, 0.0)):
        raise _busy(root, what, wait)
    try:
        yield
    finally:
        lease.release()


def _write_holder(handle: Any, what: str) -> None:
    holder = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "what": what,
        "since": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    handle.seek(0)
    handle.truncate(0)
    handle.write(json.dumps(holder))
    handle.flush()
