"""Creating a dataset version: select, split, check the channels, record.

Nothing is written until every check has passed, so a bad request leaves the store as it was.
Creating a version whose spec and index equal the newest version's records nothing and
returns that version.

`--segments spans` (kind `spans`, with `length` N samples) first cuts windows of N samples from
the store's spans (`terrainlog.labels.spans.plan_windows`), checks the version on them in
memory, then writes the windows and their labels in one transaction and records a version of
kind `window` that selects them (`param.from == spans`, `param.length == N`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from terrainlog import __version__
from terrainlog.datasets.catalog import Catalog
from terrainlog.datasets.coverage import (
    class_groups,
    few_group_warnings,
    group_folds,
    group_noun,
    rate_of_logs,
)
from terrainlog.datasets.filters import parse_filter
from terrainlog.datasets.index import (
    DatasetIndex,
    TablesAt,
    build_index,
    current_versions,
    read_tables,
)
from terrainlog.datasets.model import (
    DTYPES,
    TARGETS,
    DatasetError,
    DatasetSpec,
    DatasetVersion,
    check_name,
)
from terrainlog.datasets.steps import PAD, check_fits
from terrainlog.store import Store

if TYPE_CHECKING:
    from terrainlog.labels.spans import WindowPlan

__all__ = [
    "DEFAULT_EXCLUDED_CHANNELS",
    "LINEAR",
    "RESAMPLE_MODES",
    "SPANS",
    "Created",
    "create_dataset",
    "split_channel_name",
]

LINEAR = "linear"
# What becomes of segments of another length than the version's (see create_dataset).
RESAMPLE_MODES = (LINEAR, PAD)

# `--segments spans`: windows cut from the spans (terrainlog.labels.spans), kind `window`.
SPANS = "spans"

# Left out when --channels is not given: the source's own labels would leak the answer, and
# the travel channel is derived from the wheels.
DEFAULT_EXCLUDED_CHANNELS = ("source_label", "travel")


@dataclass(frozen=True)
class Created:
    version: DatasetVersion
    created: bool  # False: the newest version already had this spec and index
    notes: tuple[str, ...] = ()  # what was chosen for the request (fewer folds than asked)

    @property
    def warnings(self) -> tuple[str, ...]:
        """What the version's split or logs leave wanting (recorded with the version)."""
        return self.version.warnings


def create_dataset(
    store: Store,
    name: str,
    spec: DatasetSpec,
    *,
    resample: str = LINEAR,
    fit_folds: bool = False,
    on_step: Callable[[int, int], None] | None = None,
) -> Created:
    """Record a new version of dataset `name` as `spec` selects it from the store now.

    `resample` says what becomes of segments of another length than the version's: `linear`
    resamples each to the length; `pad` (step targets only) keeps each segment's own samples
    and pads the shorter ones with a NaN tail to the longest (or to `spec.length`, which no
    segment may exceed), recorded as the version's resample mode `pad`. With `fit_folds`
    (no --folds given), fewer groups than `spec.folds` give one fold per group, and the
    result's `notes` say so. `on_step` is told (phases done, 3) as the index is built, its
    channels resolved and the version recorded."""
    step = on_step or (lambda _done, _total: None)
    check_name(name)
    _check_spec_values(spec, resample)
    versions = current_versions(store)
    tables = read_tables(store, versions)
    windows = None
    if spec.kind == SPANS:
        windows, spec, tables = _span_windows(store, spec, tables)
    index = build_index(tables, spec, fit_folds=fit_folds)
    step(1, 3)
    if index.frame.empty:
        raise DatasetError(
            f"dataset {name}: no segments left of {index.candidates} {spec.kind} segments "
            f"({index.filtered_out} filtered out, {index.unlabelled} unlabelled)"
        )
    channels, channel_names = resolve_channels(store, index.frame, spec.channels)
    length, resample = resolve_length(index.frame, spec.kind, spec.length, resample)
    step(2, 3)
    if spec.targets == "step" and resample == LINEAR:
        raise DatasetError(
            f"dataset {name}: step targets need segments of one length (each step keeps its "
            f"own label), but the {spec.kind} segments would be resampled to {length} "
            "samples; choose segments of one length (windows), leave out --length, or pad "
            "the shorter segments with --resample pad"
        )
    if windows is not None and not windows.empty:  # every check passed: cut them now
        from terrainlog.labels.spans import write_windows

        write_windows(store, windows)
        versions = current_versions(store)
        index = build_index(read_tables(store, versions), spec, fit_folds=fit_folds)
    filters = tuple(str(parse_filter(text)) for text in spec.filters)  # canonical text
    notes = _folds_notes(index, spec)
    spec = replace(spec, filters=filters, channels=channels, length=length, folds=index.folds)
    catalog = Catalog(store)
    previous = catalog.versions_of(name)
    if previous and _same(previous[-1], spec, channel_names, index, resample):
        return Created(previous[-1], created=False, notes=notes)

    rate_hz, rate_warning = rate_of_logs(index.frame)
    warnings = few_group_warnings(index.frame, spec.split_by, spec.folds)
    warnings += [rate_warning] if rate_warning else []

    def make(number: int) -> DatasetVersion:
        return DatasetVersion(
            name=name,
            version=number,
            created_at=datetime.now(UTC),
            spec=spec,
            channel_names=channel_names,
            length=length,
            resample=resample,
            logs_version=versions.logs,
            segments_version=versions.segments,
            labels_version=versions.labels,
            index_sha256=index.sha256,
            counts=index.counts(),
            terrainlog_version=__version__,
            rate_hz=rate_hz,
            warnings=tuple(warnings),
            group_folds=group_folds(index.frame, spec.split_by),
            class_groups=class_groups(index.frame, spec.split_by),
        )

    added = catalog.add(name, make)
    step(3, 3)
    return Created(added, created=True, notes=notes)


def _span_windows(
    store: Store, spec: DatasetSpec, tables: TablesAt
) -> tuple[WindowPlan, DatasetSpec, TablesAt]:
    """The windows of `spec.length` samples to cut from the store's spans, the spec that
    selects them (kind window), and the tables as they will be once the windows are written."""
    import pyarrow as pa

    from terrainlog.labels.spans import plan_windows

    if spec.length is None:
        raise DatasetError(
            "--segments spans cuts windows of --length N samples inside each span; give --length"
        )
    plan = plan_windows(store, spec.length)
    if plan.spans == 0:
        raise DatasetError(
            f"{store.root}: no spans to cut windows from; label some with `terrainlog labels "
            "span LOG START END LABEL`"
        )
    chosen = ("param.from == spans", f"param.length == {spec.length}")
    spec = replace(spec, kind="window", filters=(*chosen, *spec.filters))
    segments = pa.concat_tables(
        [tables.segments, pa.Table.from_pylist(plan.segments, schema=tables.segments.schema)]
    )
    labels = pa.concat_tables(
        [tables.labels, pa.Table.from_pylist(plan.events, schema=tables.labels.schema)]
    )
    return plan, spec, replace(tables, segments=segments, labels=labels)


def _folds_notes(index: DatasetIndex, spec: DatasetSpec) -> tuple[str, ...]:
    """Say so when the split got fewer folds than the spec's (one per group)."""
    if index.folds == spec.folds:
        return ()
    one, many = group_noun(spec.split_by)
    if index.folds == 1:
        return (
            f"1 fold: --split {spec.split_by} gives one {one}; `terrainlog train` needs at "
            f"least two {many} for out-of-fold scores",
        )
    return (
        f"{index.folds} folds, one per {one}: --split {spec.split_by} gives {index.folds} "
        f"{many}, fewer than the default {spec.folds} folds (--folds N chooses)",
    )


def _check_spec_values(spec: DatasetSpec, resample: str) -> None:
    if resample not in RESAMPLE_MODES:
        raise DatasetError(f"--resample {resample!r}: expected one of {', '.join(RESAMPLE_MODES)}")
    if resample == PAD and spec.targets != "step":
        raise DatasetError(
            "--resample pad is for --targets step (the per-step pipelines read the NaN tail "
            "as a sequence's end; a segment pipeline would take it for missing samples)"
        )
    if spec.dtype not in DTYPES:
        raise DatasetError(f"dtype {spec.dtype!r}: expected one of {', '.join(DTYPES)}")
    if spec.length is not None and spec.length < 1:
        raise DatasetError(f"--length {spec.length}: need at least 1 sample")
    if spec.folds < 1:
        raise DatasetError(f"--folds {spec.folds}: need at least 1")
    if spec.targets not in TARGETS:
        raise DatasetError(f"targets {spec.targets!r}: expected one of {', '.join(TARGETS)}")


def _same(
    newest: DatasetVersion,
    spec: DatasetSpec,
    names: tuple[str, ...],
    index: DatasetIndex,
    resample: str,
) -> bool:
    return (
        newest.spec == spec
        and newest.resample == resample
        and newest.channel_names == names
        and newest.index_sha256 == index.sha256
        and newest.class_groups is not None  # recorded before groups and rates were: renew
    )


def split_channel_name(entry: str) -> tuple[str, str | None]:
    """`imu` -> (imu, None); `imu/linear_acceleration.z` -> (imu, linear_acceleration.z)."""
    channel, sep, field = entry.partition("/")
    if not channel or (sep and not field) or any(c.isspace() for c in entry):
        raise DatasetError(f"--channels entry {entry!r}: expected CHANNEL or CHANNEL/FIELD")
    return channel, field or None


def resolve_channels(
    store: Store, frame: pd.DataFrame, asked: tuple[str, ...]
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The channel entries (as asked, or the default) and the rows of X they give."""
    logs = frame.drop_duplicates("log_id")[["log_id", "log_name", "log_channels", "object_sha256"]]
    rows = [{str(k): v for k, v in row.items()} for row in logs.to_dict("records")]
    entries = asked or _default_channels(rows)
    parsed = [split_channel_name(e) for e in entries]
    _check_logs_have(rows, sorted({channel for channel, _f in parsed}))
    fields = _fields_of(store, rows, sorted({channel for channel, _f in parsed}))
    names: list[str] = []
    for channel, field in parsed:
        names += [f"{channel}/{f}" for f in _pick(fields, channel, field)]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise DatasetError(f"--channels names {', '.join(duplicated)} more than once")
    # X's rows come channel by channel (each log is read one channel after another)
    order = list(dict.fromkeys(channel for channel, _f in parsed))
    names.sort(key=lambda n: order.index(n.partition("/")[0]))  # stable within a channel
    return tuple(entries), tuple(names)


def _default_channels(rows: list[dict[str, Any]]) -> tuple[str, ...]:
    common = set(rows[0]["log_channels"])
    for row in rows[1:]:
        common &= set(row["log_channels"])
    chosen = [
        c for c in rows[0]["log_channels"] if c in common and c not in DEFAULT_EXCLUDED_CHANNELS
    ]
    if not chosen:
        raise DatasetError("the chosen logs share no sensor channel; name some with --channels")
    return tuple(chosen)


def _check_logs_have(rows: list[dict[str, Any]], channels: list[str]) -> None:
    for channel in channels:
        lacking = [r for r in rows if channel not in r["log_channels"]]
        if lacking:
            named = ", ".join(f"{r['log_name']} ({r['log_id']})" for r in lacking[:10])
            more = f" and {len(lacking) - 10} more" if len(lacking) > 10 else ""
            raise DatasetError(
                f"channel {channel!r} is missing from {len(lacking)} of {len(rows)} logs: "
                f"{named}{more}; leave them out with --filter 'channels has {channel}' or "
                "choose other --channels"
            )


def _fields_of(
    store: Store, rows: list[dict[str, Any]], channels: list[str]
) -> dict[str, list[str]]:
    """The fields of every channel, which must be the same in every chosen log."""
    seen: dict[str, tuple[list[str], str]] = {}
    for row in rows:
        with store.open_log(row) as log:
            for channel in channels:
                fields = list(log.channels[channel].fields)
                first = seen.setdefault(channel, (fields, row["log_name"]))
                if first[0] != fields:
                    raise DatasetError(
                        f"channel {channel!r} has fields {', '.join(first[0])} in log "
                        f"{first[1]} but {', '.join(fields)} in log {row['log_name']} "
                        f"({row['log_id']}); pick common fields as --channels {channel}/FIELD"
                    )
    return {channel: fields for channel, (fields, _log) in seen.items()}


def _pick(fields: dict[str, list[str]], channel: str, field: str | None) -> list[str]:
    if field is None:
        return fields[channel]
    if field not in fields[channel]:
        raise DatasetError(
            f"channel {channel!r} has no field {field!r}; it has: {', '.join(fields[channel])}"
        )
    return [field]


def resolve_length(
    frame: pd.DataFrame, kind: str, asked: int | None, resample: str = LINEAR
) -> tuple[int, str]:
    """The samples per segment in X and how segments get there: `none` (all are that
    long), `linear` or `pad` (as `resample` asks, when they are not)."""
    lengths = frame["samples"].astype("int64")
    if resample == PAD:
        length = int(lengths.max()) if asked is None else asked
        check_fits(frame, np.asarray(lengths, dtype=np.int64), length)
        return length, "none" if bool((lengths == length).all()) else PAD
    if asked is not None:
        return asked, "none" if bool((lengths == asked).all()) else LINEAR
    if lengths.nunique() == 1:
        return int(lengths.iloc[0]), "none"
    raise DatasetError(
        f"the {kind} segments vary in length ({lengths.min()} to {lengths.max()} samples, "
        f"median {int(lengths.median())}); give --length N to resample each linearly to N, "
        "or (step targets) --resample pad to pad the shorter ones to the longest"
    )
