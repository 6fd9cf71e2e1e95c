"""A derived columnar cache of one normalised file, for training reads.

Reading a normalised MCAP file decodes every record of each chunk it touches; a training load
that needs two channels of a file written as one chunk parses them all. The cache keeps each
channel's decoded samples in one flat file (per channel: values, fields x samples float64,
then valid, one byte a sample) and the file's metadata in a manifest, in a folder named by
the object's sha256, so a load maps the file once and takes the channels it wants as views,
without opening the MCAP file. It is derived data: built on demand by the first read that
asks for it, rebuilt when it is missing or does not match, never needed for correctness,
checked by `store verify`.

    <store>/cache/columnar/<sha256>/manifest.json
    <store>/cache/columnar/<sha256>/columns.bin

The manifest names the object (sha256, size and modification time: an object changed in
place is not served from its old cache), holds its metadata records, and gives each
channel's fields and offsets and the size, CRC-32 and sha256 of columns.bin. A reader checks
the sizes and the CRC-32 (seeded with the object's sha256, so the digest is bound to the object
the cache derives from: a columns.bin moved under another object's manifest fails even if it
has the same bytes count), at about 7 GB/s; a cache that fails is not served but rebuilt.
`store verify` also checks the sha256. A folder is written under a temporary
name and renamed into place, so a reader sees all of it or none; of two processes building
the same cache at once, one rename wins and the other's copy is removed.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import shutil
import uuid
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.store.files import open_regular, read_small

__all__ = [
    "CACHE_FORMAT",
    "CachedChannel",
    "CachedLog",
    "build_cache",
    "cache_problems",
    "load_cache",
]

CACHE_FORMAT = 3  # 3: the data's CRC-32 is checked on every load
CHECK_READS = True  # bench/cache_check.py turns the check off to time what it costs
MANIFEST = "manifest.json"
DATA = "columns.bin"
CHUNK = 1 << 20


@dataclass(frozen=True)
class CachedChannel:
    fields: list[str]
    values: npt.NDArray[np.float64]  # (fields, samples), a read-only view of the mapped file
    valid: npt.NDArray[np.bool_]  # (samples,)


@dataclass(frozen=True)
class CachedLog:
    metadata: dict[str, dict[str, str]]  # the normalised file's metadata records
    channels: dict[str, CachedChannel]


def _identity(source: Path) -> dict[str, int]:
    st = source.stat()
    return {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}


def _crc32(data: Any, sha256: str) -> int:
    """The CRC-32 of `data` (bytes or a buffer) seeded with the object's sha256."""
    return zlib.crc32(data, zlib.crc32(sha256.encode()))


def _file_crc32(path: Path, sha256: str) -> int:
    value = zlib.crc32(sha256.encode())
    with open_regular(path) as f:
        while block := f.read(CHUNK):
            value = zlib.crc32(block, value)
    return value


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open_regular(path) as f:
        while block := f.read(CHUNK):
            digest.update(block)
    return digest.hexdigest()


def build_cache(
    folder: Path,
    source: Path,
    sha256: str,
    metadata: dict[str, dict[str, str]],
    channels: dict[str, tuple[list[str], Any, Any]],
) -> None:
    """Write the cache of `source` (object `sha256`) into `folder` from its metadata and
    decoded channels ({channel: (fields, values, valid)}). OSError when it cannot be written."""
    tmp = folder.with_name(f".{folder.name}.{uuid.uuid4().hex[:8]}.tmp")
    tmp.mkdir(parents=True)
    try:
        entries: dict[str, Any] = {}
        with (tmp / DATA).open("wb") as out:
            for name, (fields, values, valid) in channels.items():
                data = np.ascontiguousarray(values, dtype="<f8")
                flags = np.ascontiguousarray(valid, dtype=np.uint8)
                entries[name] = {"fields": list(fields), "samples": int(flags.shape[0])}
                entries[name]["values_at"] = out.tell()
                out.write(data.tobytes())
                entries[name]["valid_at"] = out.tell()
                out.write(flags.tobytes())
                out.write(b"\0" * (-out.tell() % 8))  # keep the next values 8-byte aligned
        manifest = {
            "format": CACHE_FORMAT,
            "object_sha256": sha256,
            "object": _identity(source),
            "data": {
                "bytes": (tmp / DATA).stat().st_size,
                "sha256": _sha256(tmp / DATA),
                "crc32": _file_crc32(tmp / DATA, sha256),
            },
            "metadata": metadata,
            "channels": entries,
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest))
        try:
            tmp.rename(folder)
        except OSError:
            if not (folder / MANIFEST).is_file():  # not another builder's finished cache
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _manifest(folder: Path) -> dict[str, Any] | None:
    try:
        manifest = json.loads(read_small(folder / MANIFEST))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def _matches(manifest: dict[str, Any] | None, source: Path, sha256: str) -> bool:
    return (
        manifest is not None
        and manifest.get("format") == CACHE_FORMAT
        and manifest.get("object_sha256") == sha256
        and manifest.get("object") == _identity(source)
    )


def load_cache(folder: Path, source: Path, sha256: str) -> CachedLog | None:
    """The cache of `source`, its data file mapped once; None when the cache is missing, of
    another object, state or format, or its data file has another size or CRC-32 than it
    says."""
    manifest = _manifest(folder)
    try:
        if manifest is None or not _matches(manifest, source, sha256):
            return None
        mapped = _map(folder / DATA, int(manifest["data"]["bytes"]))
        if mapped is None:
            return None
        if CHECK_READS and _crc32(mapped, sha256) != int(manifest["data"]["crc32"]):
            return None
        channels = {}
        for name, entry in manifest["channels"].items():
            width, n = len(entry["fields"]), int(entry["samples"])
            at, flags_at = int(entry["values_at"]), int(entry["valid_at"])
            if mapped is None or flags_at != at + 8 * width * n or flags_at + n > len(mapped):
                return None
            values = mapped[at:flags_at].view("<f8").reshape(width, n)
            valid = mapped[flags_at : flags_at + n].view(np.bool_)
            channels[name] = CachedChannel(list(entry["fields"]), values, valid)
        return CachedLog(dict(manifest["metadata"]), channels)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _map(path: Path, size: int) -> npt.NDArray[np.uint8] | None:
    """The file's bytes, mapped read-only (unmapped once no view of them is left); None when
    the file is empty or has another size than `size`."""
    with open_regular(path) as f:
        if size == 0 or os.fstat(f.fileno()).st_size != size:
            return None
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(mapped, dtype=np.uint8)


def cache_problems(folder: Path, source: Path | None, sha256: str) -> list[str]:
    """What is wrong with the cache in `folder` (empty: whole), its hash included; `source`
    None means the object it was built from is gone."""
    if source is None or not source.is_file():
        return ["the cache of an object that is not in the store"]
    manifest = _manifest(folder)
    if manifest is None:
        return [f"{MANIFEST} is missing or does not read"]
    if not _matches(manifest, source, sha256):
        return ["built from another object, state of it (size or time) or cache format"]
    data = folder / DATA
    try:
        if not data.is_file():
            return [f"{DATA} is missing"]
        if data.stat().st_size != manifest["data"]["bytes"]:
            return [
                f"{DATA} has {data.stat().st_size} bytes, the manifest says "
                f"{manifest['data']['bytes']}"
            ]
        if _sha256(data) != manifest["data"]["sha256"]:
            return [f"{DATA} does not hash to the sha256 its manifest gives"]
        if _file_crc32(data, sha256) != manifest["data"]["crc32"]:
            return [f"{DATA} does not have the CRC-32 its manifest gives"]
    except (KeyError, TypeError):
        return ["the manifest lacks its data entry"]
    if load_cache(folder, source, sha256) is None:
        return ["the manifest's channel entries do not fit its data file"]
    return []
