"""The index of a dataset: which segments, with which labels, groups and folds.

Built from the logs, segments and labels tables read at given Delta versions, so the same
versions and the same spec always give the same index; its sha256 (over segment id, label,
group and fold, in the canonical order) is what a dataset version records and what loading
checks.

Order of the steps: segments of the kind whose log is in the logs table; the filters; then
segments without a current label (under the label rule) are left out and counted; at last
the groups are split into folds.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from dataclasses import dataclass, fields, replace
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from terrainlog.datasets.coverage import group_noun
from terrainlog.datasets.filters import FIELDS, apply_filters, parse_filter, telling_filters
from terrainlog.datasets.folds import assign_folds, fitted_folds
from terrainlog.datasets.model import KINDS, DatasetError, DatasetSpec
from terrainlog.labels.current import RULES, resolve
from terrainlog.segment.spec import KINDS as SPECS
from terrainlog.store import Store

__all__ = [
    "CANONICAL_ORDER",
    "DatasetIndex",
    "TableVersions",
    "TablesAt",
    "build_index",
    "current_versions",
    "index_sha256",
    "read_tables",
    "split_sha256",
]

CANONICAL_ORDER = ["log_id", "start_index", "end_index", "member", "segment_id"]
HASH_HEADER = "terrainlog-dataset-index/1"
RUN = "run"
SEGMENT = "segment"  # each segment its own group: a window-wise split, for paper comparisons

_LOG_COLUMNS = {
    "log_id": "log_id",
    "name": "log_name",
    "robot": "robot",
    "profile": "profile",
    "terrain": "terrain",
    "channels": "log_channels",
    "object_sha256": "object_sha256",
    "rate_hz": "log_rate_hz",
}
META = "meta"  # logs column map<string, string>: the named groups of the file patterns
META_PREFIX = "meta."
_LABEL_COLUMNS = {
    "segment_id": "segment_id",
    "label": "label",
    "origin": "label_origin",
    "author": "label_author",
    "confidence": "label_confidence",
    "event_id": "label_event",
    "attributes": "attributes",
}


@dataclass(frozen=True)
class TableVersions:
    logs: int
    segments: int
    labels: int | None


@dataclass(frozen=True)
class TablesAt:
    """The three tables, each as it was at its version."""

    versions: TableVersions
    logs: pa.Table
    segments: pa.Table
    labels: pa.Table


@dataclass(frozen=True)
class DatasetIndex:
    frame: pd.DataFrame  # the chosen segments, canonical order, with group and fold
    classes: tuple[str, ...]
    candidates: int
    filtered_out: int
    unlabelled: int
    sha256: str
    folds: int = 0  # the folds the segments were split into (fewer than asked: fit_folds)

    def counts(self) -> dict[str, Any]:
        """The count columns of a dataset version's row."""
        labels = [str(x) for x in self.frame["label"]]
        folds = [int(x) for x in self.frame["fold"]]
        groups = [str(x) for x in self.frame["group"]]
        groups_in: dict[int, set[str]] = {}
        for fold, group in zip(folds, groups, strict=True):
            groups_in.setdefault(fold, set()).add(group)
        per_fold = Counter(folds)
        per_fold_label = Counter(zip(folds, labels, strict=True))
        return {
            "candidates": self.candidates,
            "filtered_out": self.filtered_out,
            "unlabelled": self.unlabelled,
            "segments": len(labels),
            "groups": len(set(groups)),
            "classes": list(self.classes),
            "label_counts": [{"label": k, "count": v} for k, v in sorted(Counter(labels).items())],
            "fold_counts": [
                {"fold": f, "segments": n, "groups": len(groups_in[f])}
                for f, n in sorted(per_fold.items())
            ],
            "fold_label_counts": [
                {"fold": f, "label": label, "count": n}
                for (f, label), n in sorted(per_fold_label.items())
            ],
        }


def current_versions(store: Store) -> TableVersions:
    logs, segments = store.logs.version(), store.segments.version()
    if logs is None:
        raise DatasetError(f"{store.root}: the store has no logs yet; ingest first")
    if segments is None:
        raise DatasetError(
            f"{store.root}: the store's logs have no segments: their profile has no `segments:`; "
            "cut them with `terrainlog segment --kind window` (or patch, contact)"
        )
    return TableVersions(logs, segments, store.labels.version())


def read_tables(store: Store, versions: TableVersions) -> TablesAt:
    """The tables at `versions` (Delta time travel); a version no longer readable is an error."""
    try:
        logs = store.logs.read(versions.logs)
        segments = store.segments.read(versions.segments)
        labels = (
            store.labels.schema.empty_table()
            if versions.labels is None
            else store.labels.read(versions.labels)
        )
    except Exception as exc:  # deltalake raises its own errors for a missing version
        raise DatasetError(
            f"{store.root}: cannot read the tables at logs v{versions.logs}, segments "
            f"v{versions.segments}, labels v{versions.labels}: {exc}"
        ) from exc
    return TablesAt(versions, logs, segments, labels)


def build_index(tables: TablesAt, spec: DatasetSpec, *, fit_folds: bool = False) -> DatasetIndex:
    """The dataset index `spec` selects from `tables`. With `fit_folds` (the folds were not
    asked for), fewer groups than `spec.folds` give one fold per group instead of an error."""
    filters = [parse_filter(text) for text in spec.filters]
    _check_spec(spec)
    frame = candidate_frame(tables, spec.kind, spec.label_rule)
    candidates = len(frame)
    frame = frame[apply_filters(frame, filters)]
    passed = len(frame)
    frame = frame[frame["label"].notna()]
    _check_one_segmentation(frame, spec.kind)
    frame = frame.sort_values(CANONICAL_ORDER, kind="stable").reset_index(drop=True)
    frame["group"] = _groups(frame, spec.split_by)
    if spec.split_by != SEGMENT:
        _check_runs_stay_whole(frame, spec.split_by)
    if fit_folds:
        spec = replace(spec, folds=fitted_folds(int(frame["group"].nunique()), spec.folds))
    _check_enough_groups(frame, spec)
    frame["fold"] = assign_folds(
        frame["group"].tolist(), frame["label"].tolist(), spec.folds, spec.seed
    )
    return DatasetIndex(
        frame=frame,
        classes=tuple(sorted(frame["label"].unique())),
        candidates=candidates,
        filtered_out=candidates - passed,
        unlabelled=passed - len(frame),
        sha256=index_sha256(frame),
        folds=spec.folds,
    )


def _check_spec(spec: DatasetSpec) -> None:
    if spec.kind not in KINDS:
        raise DatasetError(f"unknown segment kind {spec.kind!r}; kinds: {', '.join(KINDS)}")
    if spec.label_rule not in RULES:
        raise DatasetError(f"unknown label rule {spec.label_rule!r}; rules: {', '.join(RULES)}")
    if spec.split_by.startswith(META_PREFIX) and len(spec.split_by) > len(META_PREFIX):
        return
    if spec.split_by not in (RUN, SEGMENT) and spec.split_by not in FIELDS:
        raise DatasetError(
            f"--split {spec.split_by!r}: expected run, segment, meta.NAME or a field: "
            f"{', '.join(FIELDS)}"
        )
    if spec.split_by == "channels":
        raise DatasetError("--split channels: a list field cannot group segments")


def candidate_frame(tables: TablesAt, kind: str, rule: str) -> pd.DataFrame:
    """Every segment of `kind` whose log is in the logs table, joined with its log and its
    current label (null where it has none); one row per segment."""
    kinds = pc.value_counts(tables.segments.column("kind")).to_pylist()
    if kind not in {k["values"] for k in kinds}:
        listed = ", ".join(f"{k['values']} ({k['counts']})" for k in kinds) or "none"
        raise DatasetError(
            f"the store has no {kind} segments; segments it has: {listed}; cut them with "
            f"`terrainlog segment --kind {kind}`"
        )
    of_kind = tables.segments.filter(pc.equal(tables.segments.column("kind"), kind))
    segments = of_kind.to_pandas().rename(
        columns={"label": "source_label", "sample_count": "samples"}
    )
    logs = tables.logs.select(list(_LOG_COLUMNS)).to_pandas().rename(columns=_LOG_COLUMNS)
    logs["log_meta"] = _log_meta(tables.logs)
    labels = resolve(tables.labels, rule).select(list(_LABEL_COLUMNS)).to_pandas()
    frame = segments.merge(logs, on="log_id", how="inner").merge(
        labels.rename(columns=_LABEL_COLUMNS), on="segment_id", how="left"
    )
    frame = frame.drop_duplicates("segment_id")
    frame["duration_s"] = (frame["end_ns"] - frame["start_ns"]) / 1e9
    frame["distance_m"] = frame["end_m"] - frame["start_m"]
    return pd.DataFrame(frame)


def _check_one_segmentation(frame: pd.DataFrame, kind: str) -> None:
    """Segments of one kind cut with different parameters do not mix in one dataset."""
    params = frame.groupby("params").size()
    if len(params) <= 1:
        return
    listed = "; ".join(f"{p} ({n} segments)" for p, n in params.items())
    order = [f.name for f in fields(SPECS[kind])] if kind in SPECS else []
    choices = telling_filters([str(p) for p in params.index], order)
    options = [" ".join(f"--filter '{text}'" for text in chosen) for chosen in choices]
    names = sorted({text.split(" ", 1)[0] for chosen in choices for text in chosen})
    raise DatasetError(
        f"the chosen {kind} segments come from {len(params)} segmentations: {listed}; "
        f"{' and '.join(names)} {'tells' if len(names) == 1 else 'tell'} them apart: choose "
        f"one with {' or '.join(options)}"
    )


def _log_meta(logs: pa.Table) -> list[dict[str, str]]:
    """Every log's metadata as a dict (empty where the table or the log has none)."""
    if META not in logs.column_names:
        return [{} for _ in range(logs.num_rows)]
    return [dict(items or ()) for items in logs.column(META).to_pylist()]


def _groups(frame: pd.DataFrame, split_by: str) -> list[str]:
    if split_by == SEGMENT:
        return [str(v) for v in frame["segment_id"]]
    if split_by.startswith(META_PREFIX):
        return _meta_groups(frame, split_by.removeprefix(META_PREFIX))
    column = "log_id" if split_by == RUN else FIELDS[split_by][0]
    return ["" if _missing(v) else str(v) for v in frame[column]]


def _meta_groups(frame: pd.DataFrame, key: str) -> list[str]:
    """The value of metadata field `key` of every segment's log; a log without it is an error
    naming the logs."""
    values = [meta.get(key) for meta in frame["log_meta"]]
    lacking = sorted({name for name, v in zip(frame["log_name"], values, strict=True) if v is None})
    if lacking:
        known = sorted({k for meta in frame["log_meta"] for k in meta})
        named = ", ".join(lacking[:10]) + (
            f" and {len(lacking) - 10} more" if len(lacking) > 10 else ""
        )
        keys = ", ".join(f"meta.{k}" for k in known) or "none"
        raise DatasetError(
            f"--split meta.{key}: {len(lacking)} of {frame['log_id'].nunique()} chosen logs have "
            f"no metadata field {key!r}: {named}; leave them out with --filter 'meta.{key} !=' "
            f"or split by another field (metadata fields of the chosen logs: {keys})"
        )
    return [str(v) for v in values]


def _check_runs_stay_whole(frame: pd.DataFrame, split_by: str) -> None:
    """A group column must be constant within each run, or a run could be on both sides."""
    per_run = frame.groupby("log_id")["group"].nunique()
    split = per_run[per_run > 1]
    if split.empty:
        return
    log_id = str(split.index[0])
    name = frame.loc[frame["log_id"] == log_id, "log_name"].iloc[0]
    raise DatasetError(
        f"--split {split_by}: run {name} ({log_id}) has segments in {int(split.iloc[0])} "
        f"groups ({len(split)} runs do), so a run would be on both sides of a split; group by "
        "run or by a column that is the same for the whole run (name, robot, profile, terrain)"
    )


def _check_enough_groups(frame: pd.DataFrame, spec: DatasetSpec) -> None:
    """Every fold needs a group of its own: name the groups when there are too few."""
    names = sorted(set(frame["group"]))
    if spec.folds <= 1 or not names or len(names) >= spec.folds:
        return
    one, many = group_noun(spec.split_by)
    shown = sorted(set(frame["log_name"] if spec.split_by == RUN else frame["group"]))
    listed = ", ".join(shown[:10]) + (f" and {len(shown) - 10} more" if len(shown) > 10 else "")
    raise DatasetError(
        f"{len(names)} groups cannot fill {spec.folds} folds without splitting a group: "
        f"--split {spec.split_by} gives {len(names)} {one if len(names) == 1 else many} "
        f"({listed}); use --folds {len(names)} or fewer"
        + (", or leave out --folds for one fold per group" if len(names) >= 2 else "")
    )


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def index_sha256(frame: pd.DataFrame) -> str:
    """sha256 of a header line and the JSON list of [segment id, label, group, fold] rows, in
    the frame's (canonical) order."""
    ids, labels, groups = (frame[c].tolist() for c in ("segment_id", "label", "group"))
    return split_sha256(ids, labels, groups, frame["fold"].tolist())


def split_sha256(
    segment_ids: list[Any], labels: list[Any], groups: list[Any], folds: list[Any]
) -> str:
    """`index_sha256` of the rows these columns make (one entry a row, in order)."""
    rows = list(zip(segment_ids, labels, groups, map(int, folds), strict=True))
    text = HASH_HEADER + "\n" + json.dumps(rows, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
