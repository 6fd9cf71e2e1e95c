"""A derived cache of each dataset version's arrays (X and valid), so a warm load reads one file.

Loading a version from the columnar caches still opens and checks every log's cache (a
quarter of a millisecond a file, however few samples it gives) and cuts and resamples each
segment: most of a patches load (0.3 m patches resampled to 64 samples). What a load makes
of the arrays depends only on the objects the segments come from and on where they are cut:
the objects' sha256 (and their size and modification time, as for the columnar cache), each
segment's object, start and end index, X's layout (rows, samples per segment, value type)
and the version's resample mode. This cache keeps X and valid as one file per version,
beside its index cache:

    <cache>/datasets/<key>.x     key: index_cache.cache_key (the version's identity and spec)

The file is one JSON line (the header), zeros up to a multiple of 64 bytes, X's bytes (C
order), then valid's bytes. The header records what the arrays derive from, their shape, and
the size, CRC-32 and sha256 of the bytes after it. A load computes what its arrays derive from
out of the checked index and the objects' identities, and serves the file only when the header
names exactly that, the file has the size it gives and its bytes have its CRC-32 (seeded with
what they derive from, so the digest is bound to the objects' sha256s; about 7 GB/s, checked
as the bytes are read); `store verify` also checks the sha256.
A file that does not match is ignored and written again by that load. Written under a
temporary name and renamed into place; arrays above MAX_BYTES are not cached."""

from __future__ import annotations

import hashlib
import json
import os
import time
import uuid
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from terrainlog.datasets.arrays import Layout
from terrainlog.datasets.index_cache import cache_key, datasets_cache_root
from terrainlog.datasets.model import DatasetVersion
from terrainlog.store import Store, StoreDamageError
from terrainlog.store.files import open_regular

__all__ = [
    "MAX_BYTES",
    "SUFFIX",
    "arrays_path",
    "arrays_problems",
    "derivation",
    "read_arrays",
    "write_arrays",
]

CACHE_FORMAT = 1  # bump it whenever arrays.read_segments would cut or resample differently
CHECK_READS = True  # bench/cache_check.py turns the check off to time what it costs
SUFFIX = ".x"
MAX_BYTES = 1 << 30  # X and valid together; a larger version is read from the columnar caches
_ALIGN = 64
TMP_AGE_S = 600  # a temporary file this old was left by a writer that died
_CHUNK = 1 << 24
_HEADER_LIMIT = 1 << 26  # bytes of a header line (about 100 bytes an object)

Arrays = tuple[npt.NDArray[np.floating], npt.NDArray[np.bool_]]


@dataclass(frozen=True)
class _Header:
    """What the header line of an arrays file says."""

    derived_from: dict[str, Any]
    shape: tuple[int, int, int]  # X's (segments, rows, samples); valid is (segments, samples)
    dtype: str
    offset: int  # where X's bytes start
    data_bytes: int  # X's and valid's bytes
    data_sha256: str
    data_crc32: int  # seeded with the derivation: `_seed`

    @property
    def x_bytes(self) -> int:
        segments, rows, samples = self.shape
        return segments * rows * samples * np.dtype(self.dtype).itemsize


def arrays_path(store: Store, info: DatasetVersion) -> Path:
    """Where the arrays of version `info` are cached."""
    return datasets_cache_root(store) / f"{cache_key(info)}{SUFFIX}"


def derivation(
    store: Store, cuts: pa.Table, layout: Layout, resample: str
) -> dict[str, Any] | None:
    """What the arrays of the segments `cuts` gives (columns object_sha256, start_index and
    end_index, in X's order) derive from, made to X's layout with the version's `resample`
    mode; None when one of the objects is missing."""
    shas = cuts.column("object_sha256").to_pylist()
    digest = hashlib.sha256()
    for column in ("start_index", "end_index"):
        digest.update(cuts.column(column).to_numpy().astype(np.int64).tobytes())
    digest.update("\n".join(shas).encode())
    objects = []
    for sha in dict.fromkeys(shas):
        identity = _identity(store, sha)
        if identity is None:
            return None
        objects.append([sha, *identity])
    return {
        "format": CACHE_FORMAT,
        "layout": [list(layout.channel_names), layout.length, np.dtype(layout.dtype).str],
        "resample": resample,
        "segments": cuts.num_rows,
        "cuts_sha256": digest.hexdigest(),
        "objects": objects,
    }


def _identity(store: Store, sha256: str, *, fetch: bool = True) -> tuple[int, int] | None:
    """(size, modification time) of the object's local file (of an S3 store: its checked
    local copy, downloaded first unless `fetch` is False); None when there is none."""
    try:
        stored = store.objects.path_of(sha256)
        local = stored if isinstance(stored, Path) else store.objects.cached(sha256)
        if local is None and fetch:
            local = store.object_path(sha256, f"object {sha256[:16]}")
        if local is None:
            return None
        stat = local.stat()
    except (OSError, StoreDamageError):
        return None
    return stat.st_size, stat.st_mtime_ns


def read_arrays(path: Path, derived_from: dict[str, Any]) -> Arrays | None:
    """X and valid from the file at `path` when it holds the arrays of `derived_from` and has
    the size its header gives; None otherwise (missing, torn, stale or of other cuts)."""
    try:
        with open_regular(path) as f:
            header = _read_header(f)
            if header is None or header.derived_from != derived_from:
                return None
            if os.fstat(f.fileno()).st_size != header.offset + header.data_bytes:
                return None
            segments, _rows, samples = header.shape
            values = np.empty(header.shape, dtype=header.dtype)
            valid = np.empty((segments, samples), dtype=np.bool_)
            f.seek(header.offset)
            crc = _seed(derived_from)
            for array in (values, valid):
                if f.readinto(array.data.cast("B")) != array.nbytes:
                    return None
                if CHECK_READS:
                    crc = zlib.crc32(array.data.cast("B"), crc)
    except OSError:
        return None
    if CHECK_READS and crc != header.data_crc32:
        return None  # bytes changed since they were written: not served, made again
    return values, valid


def _seed(derived_from: dict[str, Any]) -> int:
    """The CRC-32 every arrays file's digest starts from: that of what they derive from
    (the objects' sha256s and the cuts), so that the digest is bound to them."""
    return zlib.crc32(json.dumps(derived_from, sort_keys=True, separators=(",", ":")).encode())


def write_arrays(path: Path, derived_from: dict[str, Any], values: Any, valid: Any) -> None:
    """Cache X and valid at `path` (atomically); a store this process cannot write, or arrays
    above MAX_BYTES, are left without one."""
    if values.nbytes + valid.nbytes > MAX_BYTES:
        return
    data = [np.ascontiguousarray(values), np.ascontiguousarray(valid, dtype=np.bool_)]
    digest = hashlib.sha256()
    crc = _seed(derived_from)
    for array in data:
        digest.update(array.data.cast("B"))
        crc = zlib.crc32(array.data.cast("B"), crc)
    line = json.dumps(
        {
            "derived_from": derived_from,
            "shape": list(values.shape),
            "dtype": np.dtype(values.dtype).str,
            "data_bytes": sum(a.nbytes for a in data),
            "data_sha256": digest.hexdigest(),
            "data_crc32": crc,
        },
        separators=(",", ":"),
    ).encode()
    head = line + b"\n"
    head += b"\0" * (-len(head) % _ALIGN)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _remove_abandoned(path)
        with tmp.open("wb") as out:
            out.write(head)
            for array in data:
                out.write(array.data.cast("B"))
        tmp.rename(path)
    except OSError:
        tmp.unlink(missing_ok=True)


def _remove_abandoned(path: Path) -> None:
    """Remove the temporary files of writers of `path` that died (older than TMP_AGE_S)."""
    now = time.time()
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            if now - tmp.stat().st_mtime > TMP_AGE_S:
                tmp.unlink()
        except OSError:
            continue  # another process removed or renamed it


def _read_header(f: BinaryIO) -> _Header | None:
    """The header of the file open as `f` (its position left after the line); None when it
    does not read or its sizes do not fit its shape."""
    line = f.readline(_HEADER_LIMIT)
    try:
        raw = json.loads(line)
        header = _Header(
            derived_from=dict(raw["derived_from"]),
            shape=(int(raw["shape"][0]), int(raw["shape"][1]), int(raw["shape"][2])),
            dtype=str(np.dtype(raw["dtype"]).str),
            offset=len(line) + (-len(line) % _ALIGN),
            data_bytes=int(raw["data_bytes"]),
            data_sha256=str(raw["data_sha256"]),
            data_crc32=int(raw.get("data_crc32", -1)),  # none before: never served
        )
    except (ValueError, KeyError, TypeError, IndexError):
        return None
    segments, _rows, samples = header.shape
    if header.data_bytes != header.x_bytes + segments * samples:
        return None
    return header


def arrays_problems(store: Store, path: Path, cuts: pa.Table | None) -> list[str]:
    """What is wrong with the cached arrays at `path` (empty: whole), their hash included;
    `cuts`: the version's checked index where known (its table), to check the cuts too."""
    try:
        with open_regular(path) as f:
            header = _read_header(f)
            if header is None:
                return ["its header does not read"]
            size = os.fstat(f.fileno()).st_size
            if size != header.offset + header.data_bytes:
                return [f"has {size} bytes, its header says {header.offset + header.data_bytes}"]
            f.seek(header.offset)
            digest = hashlib.sha256()
            while block := f.read(_CHUNK):
                digest.update(block)
    except OSError as exc:
        return [f"does not read: {exc}"]
    if digest.hexdigest() != header.data_sha256:
        return ["its arrays do not hash to the sha256 its header gives"]
    return _stale(store, header.derived_from, cuts)


def _stale(store: Store, derived_from: dict[str, Any], cuts: pa.Table | None) -> list[str]:
    """Why arrays made from `derived_from` are no longer those of the store's objects or of
    the version's index (`cuts`, where known); empty when they still are."""
    try:
        objects = [(str(o[0]), int(o[1]), int(o[2])) for o in derived_from["objects"]]
        layout = derived_from["layout"]
        channel_names, length, dtype = tuple(layout[0]), int(layout[1]), str(layout[2])
        resample = str(derived_from["resample"])
    except (KeyError, TypeError, ValueError, IndexError):
        return ["its header does not say what the arrays derive from"]
    for sha, size, mtime_ns in objects:
        identity = _identity(store, sha, fetch=False)
        if identity is None and store.remote:
            continue  # no local copy to compare with: a load downloads it, then checks
        if identity is None:
            return [f"built from object {sha[:16]}…, which is not in the store"]
        if identity != (size, mtime_ns):
            return [f"built from another state (size or time) of object {sha[:16]}…"]
    if cuts is not None and not store.remote:
        now = derivation(store, cuts, Layout(channel_names, length, dtype), resample)
        if now != derived_from:
            return ["holds the arrays of other segments than its version's index"]
    return []
