"""Loading a dataset version: the same arrays, labels, groups and folds every time.

The index is rebuilt from the logs, segments and labels tables read at the Delta versions the
dataset recorded, and its sha256 must equal the recorded one; label events appended since do
not change a version. A load keeps what it needs of the checked index in the version's index
cache (index_cache.py), so later loads skip the rebuild, and its arrays in the version's
arrays cache (arrays_cache.py), so later loads read one file instead of cutting the logs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from terrainlog.datasets.arrays import DEFAULT_CACHE_BYTES, Layout, read_segments
from terrainlog.datasets.arrays_cache import arrays_path, derivation, read_arrays, write_arrays
from terrainlog.datasets.catalog import Catalog
from terrainlog.datasets.index import DatasetIndex, TableVersions, build_index, read_tables
from terrainlog.datasets.index_cache import LOAD_COLUMNS, CachedIndex, load_cached, store_cached
from terrainlog.datasets.model import DatasetError, DatasetVersion
from terrainlog.datasets.steps import PAD, read_padded, read_step_labels
from terrainlog.store import Store

__all__ = ["SIDE_COLUMNS", "SIDE_SCHEMA", "Dataset", "load_dataset", "load_index", "side_table"]

_TEXT, _INT, _FLOAT = pa.string(), pa.int64(), pa.float64()
# The side table's columns (attr.NAME columns follow, one per label attribute present, then
# meta.NAME columns, one per field of the logs' metadata).
SIDE_SCHEMA = pa.schema(
    [
        ("segment_id", _TEXT),
        ("log_id", _TEXT),
        ("log_name", _TEXT),
        ("robot", _TEXT),
        ("terrain", _TEXT),  # the log's folder terrain
        ("kind", _TEXT),
        ("member", _TEXT),
        ("start_index", _INT),
        ("end_index", _INT),
        ("samples", _INT),
        ("start_ns", _INT),
        ("end_ns", _INT),
        ("duration_s", _FLOAT),
        ("start_m", _FLOAT),
        ("end_m", _FLOAT),
        ("distance_m", _FLOAT),
        ("purity", _FLOAT),
        ("source_label", _TEXT),
        ("label", _TEXT),  # the resolved label
        ("label_origin", _TEXT),
        ("label_author", _TEXT),
        ("label_confidence", _FLOAT),
        ("label_event", _TEXT),
        ("attributes", _TEXT),  # the deciding event's JSON attributes
        ("group", _TEXT),
        ("fold", _INT),
    ]
)
SIDE_COLUMNS = SIDE_SCHEMA.names


@dataclass(frozen=True, eq=False)
class Dataset:
    """A loaded dataset version: X (segments, rows, samples), labels and side information."""

    info: DatasetVersion
    X: npt.NDArray[np.floating]
    valid: npt.NDArray[np.bool_]  # (segments, samples): every row's sample was valid
    y: npt.NDArray[np.int64]  # index into classes
    classes: tuple[str, ...]
    groups: npt.NDArray[np.str_]  # the split's groups (log ids for --split run)
    folds: npt.NDArray[np.int64]
    segments: pa.Table  # one row per segment, in X's order (SIDE_COLUMNS, attr.NAME)
    channel_names: tuple[str, ...]  # X's rows: "channel/field"
    # With step targets: (segments, samples) class codes per time step, -1 where a step has
    # no label (terrainlog.datasets.steps); None for segment targets.
    step_y: npt.NDArray[np.int64] | None = None

    @property
    def per_step(self) -> bool:
        """Whether every time step has its own label (step targets)."""
        return self.step_y is not None

    @property
    def ref(self) -> str:
        return self.info.ref

    @property
    def index_sha256(self) -> str:
        return self.info.index_sha256

    @property
    def rate_hz(self) -> float | None:
        """The clock rate of every log of the version (None: they differ, or not recorded)."""
        return self.info.rate_hz

    @property
    def labels(self) -> npt.NDArray[np.str_]:
        return np.asarray(self.classes, dtype=str)[self.y]

    def __len__(self) -> int:
        return int(self.y.shape[0])

    def fold_split(self, fold: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """(train, test) segment positions with fold `fold` held out."""
        if fold not in set(self.folds.tolist()):
            raise DatasetError(f"{self.ref} has folds {sorted(set(self.folds.tolist()))}")
        test = self.folds == fold
        return np.flatnonzero(~test), np.flatnonzero(test)


def _store(store: Store | str | Path) -> Store:
    return store if isinstance(store, Store) else Store.open(store)


def load_index(store: Store | str | Path, ref: str) -> tuple[DatasetVersion, DatasetIndex]:
    """The version `ref` names and its index, rebuilt at the recorded table versions and
    checked against the recorded sha256."""
    opened = _store(store)
    info = Catalog(opened).resolve(ref)
    return info, _rebuilt_index(opened, info)


def _rebuilt_index(store: Store, info: DatasetVersion) -> DatasetIndex:
    versions = TableVersions(info.logs_version, info.segments_version, info.labels_version)
    index = build_index(read_tables(store, versions), info.spec)
    if index.sha256 != info.index_sha256:
        raise DatasetError(
            f"{info.ref}: the index rebuilt from logs v{info.logs_version}, segments "
            f"v{info.segments_version} and labels v{info.labels_version} has sha256 "
            f"{index.sha256}, but the version recorded {info.index_sha256}; the tables' "
            "history or the selection code changed, so this version cannot be reproduced"
        )
    return index


def load_dataset(
    store: Store | str | Path,
    ref: str,
    *,
    cache_bytes: int = DEFAULT_CACHE_BYTES,
    arrays_cache: bool = True,
) -> Dataset:
    """Dataset version `ref` (NAME@N, NAME@TAG or NAME) with its arrays.

    The index comes from the version's index cache (index_cache.py) when it holds a checked
    one, and is rebuilt (and cached) otherwise. The arrays come from the version's arrays
    cache (arrays_cache.py) when it holds those of the index's segments and objects; else
    logs are read one at a time, `cache_bytes` bounding the decoded channels held at once,
    and the arrays are cached (`arrays_cache` False: neither read nor written).
    """
    opened = _store(store)
    info = Catalog(opened).resolve(ref)
    if info.spec.targets == "step":  # step labels read the whole frame
        return _load_rebuilt(opened, info, _rebuilt_index(opened, info), cache_bytes)
    cached = load_cached(opened, info)
    if cached is None or cached.table.column_names[: len(SIDE_COLUMNS)] != SIDE_COLUMNS:
        cached = store_cached(opened, info, _rebuilt_index(opened, info), side_table)
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    if arrays_cache:
        values, valid = _cached_arrays(opened, info, cached, layout, cache_bytes)
    else:
        values, valid = read_segments(opened, cached.frame(_ARRAY_COLUMNS), layout, cache_bytes)
    table = cached.table
    codes = pc.index_in(table.column("label"), value_set=pa.array(cached.classes, pa.string()))
    return Dataset(
        info=info,
        X=values,
        valid=valid,
        y=codes.to_numpy().astype(np.int64),
        classes=cached.classes,
        groups=np.asarray(table.column("group").to_pylist(), dtype=str),
        folds=table.column("fold").to_numpy().astype(np.int64),
        segments=table.drop_columns(list(LOAD_COLUMNS)),
        channel_names=info.channel_names,
    )


def _cached_arrays(
    store: Store, info: DatasetVersion, cached: CachedIndex, layout: Layout, cache_bytes: int
) -> tuple[npt.NDArray[np.floating], npt.NDArray[np.bool_]]:
    """X and valid from the version's arrays cache where it holds those of the index's
    segments and objects; else read from the logs and cached."""
    derived_from = derivation(store, cached.table, layout, info.resample)
    path = arrays_path(store, info)
    found = None if derived_from is None else read_arrays(path, derived_from)
    if found is not None:
        return found
    values, valid = read_segments(store, cached.frame(_ARRAY_COLUMNS), layout, cache_bytes)
    if derived_from is not None:
        write_arrays(path, derived_from, values, valid)
    return values, valid


_ARRAY_COLUMNS = ["log_id", "log_name", "object_sha256", "start_index", "end_index"]


def _load_rebuilt(
    opened: Store, info: DatasetVersion, index: DatasetIndex, cache_bytes: int
) -> Dataset:
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    if info.resample == PAD:  # segments of their own lengths, each with a NaN tail
        values, valid = read_padded(opened, index.frame, layout)
    else:
        values, valid = read_segments(opened, index.frame, layout, cache_bytes)
    frame = index.frame
    position = {label: i for i, label in enumerate(index.classes)}
    y = np.array([position[x] for x in frame["label"]], dtype=np.int64)
    step_y = None
    if info.spec.targets == "step":
        step_y = read_step_labels(opened, frame, info.length, index.classes, y)
    return Dataset(
        info=info,
        X=values,
        valid=valid,
        y=y,
        classes=index.classes,
        groups=np.asarray(frame["group"].tolist(), dtype=str),
        folds=frame["fold"].to_numpy(np.int64),
        segments=side_table(frame),
        channel_names=info.channel_names,
        step_y=step_y,
    )


def side_table(frame: pd.DataFrame) -> pa.Table:
    """The side columns, with each label attribute as a column attr.NAME and each field of
    the logs' metadata as a column meta.NAME (null where a log lacks it)."""
    table = pa.Table.from_pandas(frame[SIDE_COLUMNS], schema=SIDE_SCHEMA, preserve_index=False)
    table = table.replace_schema_metadata(None)
    attributes = [_attributes(raw) for raw in frame["attributes"]]
    for key in sorted({k for a in attributes for k in a}):
        table = table.append_column(f"attr.{key}", _column([a.get(key) for a in attributes]))
    metas: list[dict[str, str]] = list(frame["log_meta"]) if "log_meta" in frame else []
    for key in sorted({k for m in metas for k in m}):
        values = pa.array([m.get(key) for m in metas], pa.string())
        table = table.append_column(f"meta.{key}", values)
    return table


def _attributes(raw: Any) -> dict[str, Any]:
    if not isinstance(raw, str):
        return {}
    try:
        data = json.loads(raw)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def _column(values: list[Any]) -> pa.Array:
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())
