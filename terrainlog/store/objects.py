"""Content-addressed objects: every file in the store lives at objects/sha256/ab/cdef…"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Any, Literal

from terrainlog.store.damage import Fault, StoreDamageError
from terrainlog.store.files import BucketPath, StorePath, local_cache

__all__ = [
    "ObjectStore",
    "copy_and_hash",
    "hash_file",
    "stage_copy",
    "start_writeback",
    "sync_filesystem",
]

CHUNK = 1 << 20
_SHA256 = re.compile(r"[0-9a-f]{64}")
FICLONE = 0x40049409  # linux/fs.h: share the extents of a file (btrfs, xfs, bcachefs)


def hash_file(path: Path) -> tuple[str, int]:
    """sha256 hex digest and size of a file (read into one reused buffer: a fifth less CPU
    than a new block per read)."""
    with path.open("rb") as f:
        digest = hashlib.file_digest(f, "sha256")
        return digest.hexdigest(), f.tell()


def copy_and_hash(src: Path, dst: Path) -> tuple[str, int]:
    """Copy `src` to `dst` in one pass that also hashes it; returns (sha256, size). Not
    synced: the commit that places it syncs the whole batch (`sync_filesystem`)."""
    digest = hashlib.sha256()
    size = 0
    with src.open("rb") as fin, dst.open("wb") as fout:
        while block := fin.read(CHUNK):
            digest.update(block)
            fout.write(block)
            size += len(block)
    return digest.hexdigest(), size


def stage_copy(src: Path, dst: Path) -> Literal["reflink", "kernel", "copy"]:
    """Put a copy of `src` at `dst` the cheapest way the filesystem allows: a reflink (shared
    extents, copy on write), else an in-kernel copy, else a plain one. Returns which it was.

    Never a hard link: the object would be the user's own file, so an edit of the source in
    place would change a content-addressed object (and making it read-only would change the
    user's file)."""
    with src.open("rb") as fin, dst.open("wb") as fout:
        try:
            fcntl.ioctl(fout.fileno(), FICLONE, fin.fileno())
            return "reflink"
        except OSError:
            pass
        size = os.fstat(fin.fileno()).st_size
        try:
            while os.copy_file_range(fin.fileno(), fout.fileno(), CHUNK * 64) > 0:
                pass
        except OSError as exc:
            if exc.errno not in (errno.EXDEV, errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
                raise
        else:
            if os.fstat(fout.fileno()).st_size == size:
                start_writeback(fout.fileno())
                return "kernel"
        fin.seek(0)
        fout.seek(0)
        fout.truncate()
        shutil.copyfileobj(fin, fout, CHUNK)
        fout.flush()
        start_writeback(fout.fileno())
        return "copy"


def _libc(function: str) -> Any:
    """`function` of the C library: from the process's own symbols (no `find_library`, which
    imports subprocess and may run ldconfig: 10-20 ms of every ingest's start), else from
    the library found by name; None where neither has it."""
    try:
        return getattr(ctypes.CDLL(None, use_errno=True), function)
    except (OSError, AttributeError):
        pass
    from ctypes.util import find_library

    name = find_library("c")
    try:
        return getattr(ctypes.CDLL(name or "libc.so.6", use_errno=True), function)
    except (OSError, AttributeError):
        return None


SYNCFS = _libc("syncfs")
SYNC_FILE_RANGE = _libc("sync_file_range")
SYNC_FILE_RANGE_WRITE = 2  # linux/fs.h: start writeback of the range's dirty pages, no wait
if SYNC_FILE_RANGE is not None:
    SYNC_FILE_RANGE.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]


def start_writeback(target: Path | int) -> None:
    """Ask the kernel to start writing a staged file (a path or an open descriptor) to disk,
    without waiting: its bytes then go to disk while the next log is read, and the batch's
    sync at commit finds little left to do. Durability still comes from that sync; where
    the call is missing, nothing happens."""
    if SYNC_FILE_RANGE is None:
        return
    if isinstance(target, int):
        SYNC_FILE_RANGE(target, 0, 0, SYNC_FILE_RANGE_WRITE)
        return
    handle = os.open(target, os.O_RDONLY)
    try:
        SYNC_FILE_RANGE(handle, 0, 0, SYNC_FILE_RANGE_WRITE)
    finally:
        os.close(handle)


def sync_filesystem(folder: Path) -> None:
    """Make every write on the filesystem of `folder` durable with one call (syncfs): a
    batch's files and the folders they were renamed into. Falls back to sync()."""
    if SYNCFS is not None:
        handle = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            if SYNCFS(handle) == 0:
                return
        finally:
            os.close(handle)
    os.sync()


class ObjectStore:
    """The objects of a store: objects/sha256/ab/cdef… in its folder or under its S3 prefix.

    On S3 an object is placed with one PUT that refuses to overwrite (If-None-Match: *), and
    read through a local content-addressed cache (`files.local_cache()`/objects/<sha256>):
    an object never changes, so a copy checked against its hash once is right forever."""

    def __init__(self, root: StorePath) -> None:
        self.root = root / "objects" / "sha256"

    def path_of(self, sha256: str) -> StorePath:
        """Where object `sha256` lies; a name that is not a sha256 (read from a row or a
        journal entry someone planted: `../..`, an absolute path) is a `path-outside`
        StoreDamageError, so that it can never lead outside objects/."""
        if not isinstance(sha256, str) or not _SHA256.fullmatch(sha256):
            raise StoreDamageError.of(
                Fault(
                    "path-outside",
                    self.root,
                    f"an object named {str(sha256)[:80]!r}, which is not a sha256 "
                    "(objects are named by theirs)",
                )
            )
        return self.root / sha256[:2] / sha256[2:]

    def has(self, sha256: str) -> bool:
        return self.path_of(sha256).is_file()

    def place(self, staged: Path, sha256: str) -> bool:
        """Move a staged file into place (atomic rename, or one PUT that refuses to
        overwrite on S3); False if the object already exists."""
        target = self.path_of(sha256)
        if isinstance(target, BucketPath):
            return self._upload(staged, target, sha256)
        if target.is_file():
            staged.unlink(missing_ok=True)
            return False
        try:
            try:
                staged.replace(target)
            except FileNotFoundError:  # the first object of its prefix folder (or no staged)
                target.parent.mkdir(parents=True, exist_ok=True)
                staged.replace(target)
        except OSError:  # another filesystem: copy next to the target, then rename
            tmp = target.with_suffix(".partial")
            shutil.copyfile(staged, tmp)
            tmp.replace(target)
            staged.unlink(missing_ok=True)
        target.chmod(0o444)
        return True

    def remove(self, sha256: str) -> None:
        path = self.path_of(sha256)
        if isinstance(path, Path) and path.parent.is_symlink():
            return  # objects/sha256/ab/ led elsewhere: never remove through it
        path.unlink(missing_ok=True)

    def cached(self, sha256: str) -> Path | None:
        """The local copy of an S3 store's object, if one was made (None in a folder)."""
        if not isinstance(self.root, BucketPath):
            return None
        path = local_cache() / "objects" / sha256
        return path if path.is_file() else None

    def fetch(self, sha256: str, *, fresh: bool = False) -> Path:
        """A local file with the object's bytes: the object itself in a folder; on S3 the
        cached copy, downloaded (again, when `fresh`) and checked against its sha256 (a
        mismatch is an `object-corrupt` StoreDamageError)."""
        remote = self.path_of(sha256)
        if not isinstance(remote, BucketPath):
            return remote
        local = local_cache() / "objects" / sha256
        if local.is_file() and not fresh:
            return local
        local.parent.mkdir(parents=True, exist_ok=True)
        part = local.with_name(f".{sha256}.{uuid.uuid4().hex}.part")
        try:
            try:
                remote.download(part)
            except FileNotFoundError:
                raise StoreDamageError.of(
                    Fault("object-missing", remote, f"object {sha256[:16]}… is missing")
                ) from None
            if hash_file(part)[0] != sha256:
                raise StoreDamageError.of(
                    Fault(
                        "object-corrupt",
                        remote,
                        f"object {sha256[:16]}…: its bytes do not hash to its name",
                    )
                )
            if not local.is_file():  # a copy already there is right (and caches name its state)
                part.chmod(0o444)
                part.replace(local)
        finally:
            part.unlink(missing_ok=True)
        return local

    def _upload(self, staged: Path, target: BucketPath, sha256: str) -> bool:
        placed = target.upload(staged, if_absent=True)
        local = local_cache() / "objects" / sha256
        if local.is_file():  # the same bytes: keep the copy whose state caches recorded
            staged.unlink(missing_ok=True)
            return placed
        local.parent.mkdir(parents=True, exist_ok=True)
        try:  # the staged file is the object: keep it as the cached copy
            staged.chmod(0o444)
            staged.replace(local)
        except OSError:
            staged.unlink(missing_ok=True)
        return placed
