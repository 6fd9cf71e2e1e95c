"""Content-addressed objects: every file in the store lives at objects/sha256/ab/cdef…"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

__all__ = ["ObjectStore", "copy_and_hash", "hash_file"]

CHUNK = 1 << 20


def hash_file(path: Path) -> tuple[str, int]:
    """sha256 hex digest and size of a file."""
    digest = hashlib.sha256()
    size = 0
    with path.open("rb") as f:
        while block := f.read(CHUNK):
            digest.update(block)
            size += len(block)
    return digest.hexdigest(), size


def copy_and_hash(src: Path, dst: Path) -> tuple[str, int]:
    """Copy `src` to `dst` in one pass that also hashes it; returns (sha256, size)."""
    digest = hashlib.sha256()
    size = 0
    with src.open("rb") as fin, dst.open("wb") as fout:
        while block := fin.read(CHUNK):
            digest.update(block)
            fout.write(block)
            size += len(block)
        fout.flush()
        os.fsync(fout.fileno())
    return digest.hexdigest(), size


class ObjectStore:
    def __init__(self, root: Path) -> None:
        self.root = root / "objects" / "sha256"

    def path_of(self, sha256: str) -> Path:
        return self.root / sha256[:2] / sha256[2:]

    def has(self, sha256: str) -> bool:
        return self.path_of(sha256).is_file()

    def place(self, staged: Path, sha256: str) -> bool:
        """Move a staged file into place (atomic rename); False if the object already exists."""
        target = self.path_of(sha256)
        if target.is_file():
            staged.unlink(missing_ok=True)
            return False
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            staged.replace(target)
        except OSError:  # another filesystem: copy next to the target, then rename
            tmp = target.with_suffix(".partial")
            shutil.copyfile(staged, tmp)
            tmp.replace(target)
            staged.unlink(missing_ok=True)
        target.chmod(0o444)
        return True

    def remove(self, sha256: str) -> None:
        self.path_of(sha256).unlink(missing_ok=True)
