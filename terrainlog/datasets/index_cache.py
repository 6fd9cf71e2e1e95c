"""A derived cache of each dataset version's loaded index, so a load need not rebuild it.

Rebuilding a version's index reads three Delta tables at their pinned versions, resolves
labels, joins, filters, sorts and splits, which costs more than reading the arrays from the
columnar caches. What a load needs of the index (the side table, the objects of the logs, the
classes) depends only on the version's row: its spec, its pinned table versions and its
index sha256. This cache keeps that as one Arrow IPC file per version, named by the sha256 of
the row's identity (so a version recorded again, or another store's version, never meets an
old file), under `<cache>/datasets/<key>.arrow` beside the columnar caches.

It is never trusted unchecked, and the checks are cheap: the file starts with the sha256 of
the rest of it (a damaged or torn file fails), and the index sha256 is computed again from
the cached segment ids, labels, groups and folds and must equal the version's (a file of
another selection fails). A file that fails is removed and the index rebuilt the full way.
Written under a temporary name and renamed into place. `cache_problems` and
`store_cache_problems` list what is wrong with every cached file (for `store verify`).
"""

from __future__ import annotations

import hashlib
import json
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa

from terrainlog.datasets.index import HASH_HEADER, DatasetIndex, split_sha256
from terrainlog.datasets.model import DatasetVersion
from terrainlog.store import Store
from terrainlog.store.files import open_regular

__all__ = [
    "CachedIndex",
    "cache_path",
    "cache_problems",
    "datasets_cache_root",
    "load_cached",
    "store_cache_problems",
    "store_cached",
]

CACHE_FORMAT = 1
SUFFIX = ".arrow"
_DIGEST = 64  # hex sha256 of the payload, then a newline, then the Arrow IPC file
LOAD_COLUMNS = ("object_sha256",)  # besides the side table's: what the arrays read needs
_SPLIT = ("segment_id", "label", "group", "fold")
ORPHAN = "the index cache of no dataset version in the store"


@dataclass(frozen=True)
class CachedIndex:
    """What a load needs of a version's index: the side table with the logs' objects."""

    table: pa.Table  # SIDE_COLUMNS, attr.NAME, meta.NAME, then LOAD_COLUMNS
    classes: tuple[str, ...]

    def frame(self, columns: list[str]) -> pd.DataFrame:
        """Some columns as a pandas frame (for the arrays read)."""
        return pd.DataFrame(
            {c: self.table.column(c).to_numpy(zero_copy_only=False) for c in columns}
        )


def datasets_cache_root(store: Store) -> Path:
    """Where the index caches lie: beside the columnar caches (cache/columnar/ locally)."""
    return store.cache_folder("-").parent.parent / "datasets"


def cache_key(info: DatasetVersion) -> str:
    """sha256 of what the cached index is derived from: the version's row identity."""
    identity = {
        "format": CACHE_FORMAT,
        "index_header": HASH_HEADER,
        "ref": info.ref,
        "created_at": info.created_at.isoformat(),
        "spec": repr(info.spec),
        "tables": [info.logs_version, info.segments_version, info.labels_version],
        "index_sha256": info.index_sha256,
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def cache_path(store: Store, info: DatasetVersion) -> Path:
    return datasets_cache_root(store) / f"{cache_key(info)}{SUFFIX}"


def _payload(path: Path) -> bytes | None:
    """The file's Arrow bytes when its leading digest matches them; None otherwise."""
    try:
        with open_regular(path) as f:  # a link or a FIFO planted there is no cache
            raw = f.read()
    except OSError:
        return None
    digest, payload = raw[:_DIGEST], raw[_DIGEST + 1 :]
    if hashlib.sha256(payload).hexdigest().encode() != digest:
        return None
    return payload


def _read(payload: bytes) -> tuple[pa.Table, tuple[str, ...]] | None:
    try:
        table = pa.ipc.open_file(pa.py_buffer(payload)).read_all()
        meta = table.schema.metadata or {}
        classes = tuple(json.loads(meta[b"classes"]))
    except (pa.ArrowException, KeyError, ValueError, TypeError):
        return None
    return table.replace_schema_metadata(None), classes


def _split_sha256(table: pa.Table) -> str | None:
    if any(c not in table.column_names for c in _SPLIT):
        return None
    ids, labels, groups, folds = (table.column(c).to_pylist() for c in _SPLIT)
    return split_sha256(ids, labels, groups, folds)


def load_cached(store: Store, info: DatasetVersion) -> CachedIndex | None:
    """The cached index of `info`, checked; None (and the file removed) when it is missing,
    damaged, or not of this version's selection."""
    path = cache_path(store, info)
    payload = _payload(path)
    read = None if payload is None else _read(payload)
    if read is None or _split_sha256(read[0]) != info.index_sha256:
        if payload is not None or path.exists():
            path.unlink(missing_ok=True)
        return None
    return CachedIndex(*read)


def store_cached(
    store: Store,
    info: DatasetVersion,
    index: DatasetIndex,
    side_table: Callable[[pd.DataFrame], pa.Table],
) -> CachedIndex:
    """Cache what a load needs of `index` (built and checked against `info`); a store this
    process cannot write is left without a cache."""
    table = side_table(index.frame)
    for column in LOAD_COLUMNS:
        table = table.append_column(column, pa.array(index.frame[column].tolist(), pa.string()))
    cached = CachedIndex(table, index.classes)
    path = cache_path(store, info)
    meta = {b"classes": json.dumps(list(index.classes)).encode()}
    sink = pa.BufferOutputStream()
    with pa.ipc.new_file(sink, table.schema.with_metadata(meta)) as writer:
        writer.write_table(table)
    payload = sink.getvalue().to_pybytes()
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload)
        tmp.rename(path)
    except OSError:
        tmp.unlink(missing_ok=True)
    return cached


def store_cache_problems(store: Store, *, orphans: bool = True) -> list[tuple[Path, str]]:
    """`cache_problems` against the store's dataset versions (for `store verify`); `orphans`
    False leaves out files of no version (the caches of S3 stores share one folder)."""
    from terrainlog.datasets.catalog import Catalog

    problems = cache_problems(store, Catalog(store).all_versions())
    return [(p, why) for p, why in problems if orphans or why != ORPHAN]


def cache_problems(store: Store, versions: list[DatasetVersion]) -> list[tuple[Path, str]]:
    """(file, problem) of every index cache file that is damaged, or of no version among
    `versions` (the store's), or whose index is not that version's; and of every cached
    arrays file (arrays_cache.py) that is damaged, stale or of no version."""
    root = datasets_cache_root(store)
    if not root.is_dir():
        return []
    known = {cache_key(v): v for v in versions}
    problems: list[tuple[Path, str]] = []
    tables: dict[str, pa.Table] = {}
    for path in sorted(root.glob(f"*{SUFFIX}")):
        info = known.get(path.name.removesuffix(SUFFIX))
        payload = _payload(path)
        read = None if payload is None else _read(payload)
        if info is None:
            problems.append((path, ORPHAN))
        elif payload is None:
            problems.append((path, "does not hash to the sha256 it starts with"))
        elif read is None:
            problems.append((path, "does not read as an Arrow file with its classes"))
        elif _split_sha256(read[0]) != info.index_sha256:
            problems.append((path, f"holds another index than {info.ref} recorded"))
        else:
            tables[info.ref] = read[0]
    return problems + _arrays_problems(store, root, known, tables)


def _arrays_problems(
    store: Store, root: Path, known: dict[str, DatasetVersion], tables: dict[str, pa.Table]
) -> list[tuple[Path, str]]:
    """The cached arrays' problems; their cuts are checked where the version's index cache
    is whole (`tables`: its table by version ref)."""
    from terrainlog.datasets.arrays_cache import SUFFIX as ARRAYS
    from terrainlog.datasets.arrays_cache import arrays_problems

    problems: list[tuple[Path, str]] = []
    for path in sorted(root.glob(f"*{ARRAYS}")):
        info = known.get(path.name.removesuffix(ARRAYS))
        if info is None:
            problems.append((path, ORPHAN))
            continue
        found = arrays_problems(store, path, tables.get(info.ref))
        problems += [(path, f"arrays of {info.ref}: {problem}") for problem in found]
    return problems
