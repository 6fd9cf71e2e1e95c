"""Per-step labels of a dataset with step targets: every segment a sequence, every time step
its own label.

A step's label is the label the source gave that sample (the log's `source_label` channel:
BorealTC's MIXED run labels each row) when the segment's current label came from the source
and its log has that channel; otherwise (folder-labelled runs, a human or imported label)
every step of the segment takes the segment's current label, since a label event names the
whole segment. Steps the source left unlabelled, invalid label samples, and labels that are
not among the dataset's classes get -1 (no label: neither trained on nor scored).

The labels come from the same content-addressed log objects as X, so a version's step
labels never change.

Two more things turn a loaded version into what the per-step pipelines take:

- `run_sequences(dataset)`: the whole continuous runs as sequences. Abutting or overlapping
  segments of one log in one fold (windows with stride <= length tile a run) join into one
  sequence; a segment with an invalid sample, a gap or another fold starts a new one. The
  sequences keep their own lengths: X is padded at the end with NaN on every row (the mark
  the per-step pipelines read as a sequence's end), `valid` is false and `step_y` NO_LABEL
  there, so nothing past a run's end is trained on or scored, and no run is cut.
- `read_padded(store, frame, layout)`: the arrays of a version made with `--resample pad`
  (segments of unequal length, step targets): each segment's own samples from the start of
  its row, then a NaN tail on every row to the version's length (the longest segment, or
  `--length N`), `valid` false there, and `read_step_labels` gives the tail NO_LABEL. The
  NaN tail is the sequences' end mark of `terrainlog.models.puppy.sequences`, so the
  per-step pipelines take X as it is; `own_steps` is the mask of each segment's real steps
  (from the side table's `samples`), which training and scoring keep to.
- `truth_step_labels(store, dataset, truths)`: per-step labels from a per-sample truth kept
  beside the store (`StepTruth`, such as a simulator's terrain under the robot at every
  stamp): each step takes the truth at its clock time (the latest truth sample at or before
  it), so the labels switch where the truth switched. `truth_label_events` labels whole
  segments by the truth's majority, as label events.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa

from terrainlog.datasets.arrays import Layout, _logs
from terrainlog.datasets.model import DatasetError
from terrainlog.store import Store

if TYPE_CHECKING:
    from terrainlog.datasets.load import Dataset
    from terrainlog.labels.events import LabelEvent

__all__ = [
    "NO_LABEL",
    "PAD",
    "SOURCE_CHANNEL",
    "StepTruth",
    "check_fits",
    "own_steps",
    "read_padded",
    "read_step_labels",
    "run_sequences",
    "truth_label_events",
    "truth_step_labels",
]

NO_LABEL = -1
PAD = "pad"  # the resample mode of a version whose shorter segments end in a NaN tail
SOURCE_CHANNEL = "source_label"
_FIELD = "terrain"
_SOURCE_ORIGIN = "source"

I64 = npt.NDArray[np.int64]
Bools = npt.NDArray[np.bool_]


def read_step_labels(
    store: Store, frame: pd.DataFrame, length: int, classes: tuple[str, ...], y: I64
) -> I64:
    """(segments, length) class codes per step, NO_LABEL where a step has none and past the
    end of a segment shorter than `length` (a padded version); `frame` is the index's frame
    (canonical order) and `y` its segments' codes."""
    starts = frame["start_index"].to_numpy(np.int64)
    own = np.minimum(frame["end_index"].to_numpy(np.int64) - starts, length)
    out = np.where(own_steps(own, length), y[:, None], NO_LABEL).astype(np.int64)
    origins = frame["label_origin"].to_numpy()
    from_source = np.asarray([o == _SOURCE_ORIGIN for o in origins], dtype=bool)
    for first, stop, log_row, _name in _logs(frame):
        if not from_source[first:stop].any():
            continue
        codes = _source_codes(store, log_row, classes)
        if codes is None:
            continue
        for i in range(first, stop):
            if from_source[i]:
                out[i, : own[i]] = codes[starts[i] : starts[i] + own[i]]
    return out


def own_steps(lengths: npt.ArrayLike, samples: int) -> Bools:
    """(segments, samples): the steps before each segment's own end (`lengths`), the rest
    being a padded version's NaN tail."""
    ends = np.asarray(lengths, dtype=np.int64)
    inside: Bools = np.arange(samples)[None, :] < ends[:, None]
    return inside


def read_padded(
    store: Store, frame: pd.DataFrame, layout: Layout
) -> tuple[npt.NDArray[np.floating], Bools]:
    """X (segments, rows, layout.length) and valid of a padded version: each segment's own
    samples, then NaN on every row (valid false) up to the length. A segment longer than the
    length is a DatasetError naming it. Each log is read whole, once."""
    starts = frame["start_index"].to_numpy(np.int64)
    ends = frame["end_index"].to_numpy(np.int64)
    check_fits(frame, ends - starts, layout.length)
    rows, length = len(layout.channel_names), layout.length
    values = np.full((len(frame), rows, length), np.nan, dtype=layout.dtype)
    valid = np.zeros((len(frame), length), dtype=bool)
    channels = layout.channels()
    for first, stop, log_row, name in _logs(frame):
        with store.open_log(log_row, columnar=True) as log:
            missing = [
                f"{c}/{f}"
                for c, fs in channels.items()
                for f in fs
                if c not in log.channels or f not in log.channels[c].fields
            ]
            if missing:
                raise DatasetError(f"log {name} ({log.path}) has no {missing[0]}")
            read = log.read_many(dict(channels), copy=False)
        data = np.concatenate([read[c].values for c in channels], axis=0)
        ok = np.logical_and.reduce([read[c].valid for c in channels])
        for i in range(first, stop):
            n = int(ends[i] - starts[i])
            values[i, :, :n] = data[:, starts[i] : ends[i]]
            valid[i, :n] = ok[starts[i] : ends[i]]
    return values, valid


def check_fits(frame: pd.DataFrame, lengths: I64, length: int) -> None:
    """Refuse segments longer than a padded version's length, naming the longest."""
    longer = np.flatnonzero(lengths > length)
    if len(longer):
        worst = int(longer[np.argmax(lengths[longer])])
        row = frame.iloc[worst]
        raise DatasetError(
            f"{len(longer)} segments are longer than --length {length}, the longest segment "
            f"{row['segment_id']} of log {row['log_name']} with {int(lengths[worst])} samples; "
            "padding never cuts a segment: give --length of at least that, or leave it out"
        )


def _source_codes(store: Store, log_row: dict[str, Any], classes: tuple[str, ...]) -> I64 | None:
    """The log's per-sample labels as codes into `classes` (None: the log has none)."""
    with store.open_log(log_row) as log:
        if SOURCE_CHANNEL not in log.channels:
            return None
        names = _label_names(log.metadata)
        read = log.read_many({SOURCE_CHANNEL: [_FIELD]})[SOURCE_CHANNEL]
    lookup = np.asarray([classes.index(n) if n in classes else NO_LABEL for n in names], np.int64)
    raw = np.where(read.valid, read.values[0], np.nan)
    known = np.isfinite(raw) & (raw >= 0) & (raw < len(lookup))
    codes = np.full(raw.shape, NO_LABEL, dtype=np.int64)
    codes[known] = lookup[raw[known].astype(np.int64)]
    return codes


def _label_names(metadata: dict[str, dict[str, str]]) -> list[str]:
    for record in metadata.values():
        text = record.get("label_names")
        if text:
            names = json.loads(text).get(SOURCE_CHANNEL)
            if isinstance(names, list):
                return [str(n) for n in names]
    return []


# --- whole runs as sequences ---------------------------------------------------------------


@dataclass
class _Run:
    """The segments (positions) of one sequence and the clock samples it spans."""

    log_id: str
    fold: int
    start: int
    end: int
    members: list[int]


def run_sequences(dataset: Dataset) -> Dataset:
    """The dataset's whole continuous runs as sequences of their own lengths (see the
    module docstring); y is each run's most common segment label."""
    if dataset.step_y is None:
        raise DatasetError(f"{dataset.ref}: whole runs as sequences need step targets")
    if dataset.info.resample != "none":
        raise DatasetError(f"{dataset.ref}: resampled segments cannot be joined into runs")
    runs = _runs(dataset)
    if not runs:
        raise DatasetError(f"{dataset.ref}: no segment without invalid samples to join")
    longest = max(r.end - r.start for r in runs)
    n, rows = len(runs), dataset.X.shape[1]
    X = np.full((n, rows, longest), np.nan, dtype=dataset.X.dtype)
    step_y = np.full((n, longest), NO_LABEL, dtype=np.int64)
    valid = np.zeros((n, longest), dtype=bool)
    starts = dataset.segments.column("start_index").to_numpy()
    width = dataset.X.shape[2]
    for k, run in enumerate(runs):
        for i in run.members:
            offset = int(starts[i]) - run.start
            X[k, :, offset : offset + width] = dataset.X[i]
            step_y[k, offset : offset + width] = dataset.step_y[i]
        valid[k, : run.end - run.start] = True
    y = np.asarray([np.bincount(dataset.y[r.members]).argmax() for r in runs], np.int64)
    first = [r.members[0] for r in runs]
    return dataclasses.replace(
        dataset,
        X=X,
        valid=valid,
        y=y,
        groups=dataset.groups[first],
        folds=dataset.folds[first],
        segments=_run_rows(dataset, runs, y),
        step_y=step_y,
    )


def _runs(dataset: Dataset) -> list[_Run]:
    """Runs of whole, abutting or overlapping segments of one log and fold (canonical
    order: by log, then start)."""
    table = dataset.segments
    log_ids = table.column("log_id").to_pylist()
    starts = table.column("start_index").to_numpy()
    whole: Bools = np.asarray(dataset.valid.all(axis=1), dtype=bool)
    width = dataset.X.shape[2]
    runs: list[_Run] = []
    for i in np.lexsort((starts, np.asarray(log_ids, dtype=str))):
        if not whole[i]:
            continue
        start, fold, log_id = int(starts[i]), int(dataset.folds[i]), str(log_ids[i])
        last = runs[-1] if runs else None
        if last and last.log_id == log_id and last.fold == fold and start <= last.end:
            last.end = max(last.end, start + width)
            last.members.append(int(i))
        else:
            runs.append(_Run(log_id, fold, start, start + width, [int(i)]))
    return runs


def _run_rows(dataset: Dataset, runs: list[_Run], y: I64) -> pa.Table:
    """The side table of the runs: their first segment's row, spanning the whole run."""
    table = dataset.segments.take([r.members[0] for r in runs])
    rate = dataset.rate_hz
    last_ends = dataset.segments.column("end_ns").take([r.members[-1] for r in runs])
    ends = last_ends.to_pylist()
    ids = dataset.segments.column("segment_id").to_pylist()
    changes: dict[str, Any] = {
        "segment_id": [f"{ids[r.members[0]]}+{len(r.members) - 1}" for r in runs],
        "end_index": [r.end for r in runs],
        "samples": [r.end - r.start for r in runs],
        "end_ns": ends,
        "duration_s": [(r.end - r.start) / rate if rate else None for r in runs],
        "label": [dataset.classes[int(code)] for code in y],
    }
    for name, values in changes.items():
        position = table.schema.get_field_index(name)
        field = table.schema.field(position)
        table = table.set_column(position, field, pa.array(values, field.type))
    return table.append_column("joined_segments", pa.array([len(r.members) for r in runs]))


# --- a per-sample truth as the label source ------------------------------------------------


@dataclass(frozen=True)
class StepTruth:
    """A log's label at every stamp of an outside truth (a simulator's terrain)."""

    time_ns: I64  # increasing
    labels: npt.NDArray[np.str_]

    def __post_init__(self) -> None:
        if len(self.time_ns) != len(self.labels) or len(self.time_ns) == 0:
            raise DatasetError("a step truth needs one label per stamp, and at least one")
        if np.any(np.diff(self.time_ns) <= 0):
            raise DatasetError("a step truth's stamps must increase")

    def at(self, times_ns: I64) -> npt.NDArray[np.str_]:
        """The label at each time: the latest truth sample at or before it ("" before the
        first, or more than 1.5 truth periods after the last)."""
        period = float(np.median(np.diff(self.time_ns))) if len(self.time_ns) > 1 else 0.0
        index = np.searchsorted(self.time_ns, times_ns, side="right") - 1
        inside = (index >= 0) & (times_ns - self.time_ns[-1] <= 1.5 * period)
        out = np.full(len(times_ns), "", dtype=object)
        out[inside] = self.labels[index[inside]]
        return np.asarray(out, dtype=str)


def truth_step_labels(store: Store, dataset: Dataset, truths: Mapping[str, StepTruth]) -> Dataset:
    """`dataset` with the steps of every log that `truths` names (by log name) labelled by
    that truth; labels outside the dataset's classes and times the truth does not cover are
    NO_LABEL, and the steps of other logs keep their labels."""
    if dataset.step_y is None:
        raise DatasetError(f"{dataset.ref}: a truth per step needs a dataset with step targets")
    names = dataset.segments.column("log_name").to_pylist()
    unknown = sorted(set(truths) - set(names))
    if unknown:
        raise DatasetError(f"{dataset.ref} has no log named {unknown[0]!r} (truth given)")
    lookup = {c: k for k, c in enumerate(dataset.classes)}
    step_y = dataset.step_y.copy()
    for log_row, positions in _log_positions(store, dataset, set(truths)):
        truth = truths[str(log_row["name"])]
        for i, times in _segment_times(store, log_row, dataset, positions):
            codes = [lookup.get(label, NO_LABEL) for label in truth.at(times).tolist()]
            step_y[i, : len(codes)] = codes
    return dataclasses.replace(dataset, step_y=step_y)


def truth_label_events(
    store: Store,
    segment_rows: Iterable[Mapping[str, Any]],
    truths: Mapping[str, StepTruth],
    *,
    author: str = "simulator-truth",
    note: str = "SYNTHETIC: the simulator's terrain",
) -> list[LabelEvent]:
    """A label event per segment (rows of the segments table) of a log `truths` names:
    the truth's most common label over the segment's samples, its share as confidence."""
    from terrainlog.labels.events import LabelEvent

    logs = {r["log_id"]: r for r in store.logs_table().to_pylist()}
    out = []
    for row in segment_rows:
        log_row = logs.get(row["log_id"])
        if log_row is None or log_row["name"] not in truths:
            continue
        with store.open_log(log_row) as log:
            times = log.times_ns(int(row["start_index"]), int(row["end_index"]))
        labels = truths[log_row["name"]].at(times)
        names, counts = np.unique(labels[labels != ""], return_counts=True)
        if len(names) == 0:
            continue
        best = int(np.argmax(counts))
        confidence = float(counts[best] / len(labels))
        out.append(
            LabelEvent(str(row["segment_id"]), str(names[best]), author, "human", confidence, note)
        )
    return out


def _log_positions(
    store: Store, dataset: Dataset, names: set[str]
) -> Iterable[tuple[dict[str, Any], list[int]]]:
    """(the log's row, positions of its segments in the dataset) of each log named."""
    logs = {r["log_id"]: r for r in store.logs_table().to_pylist() if r["name"] in names}
    log_ids = dataset.segments.column("log_id").to_pylist()
    for log_id, row in logs.items():
        positions = [i for i, x in enumerate(log_ids) if x == log_id]
        if positions:
            yield row, positions


def _segment_times(
    store: Store, log_row: dict[str, Any], dataset: Dataset, positions: list[int]
) -> Iterable[tuple[int, I64]]:
    """(position, clock times of its real steps) of the log's segments."""
    if dataset.info.resample != "none":
        raise DatasetError(f"{dataset.ref}: resampled segments have no clock time per step")
    starts = dataset.segments.column("start_index").to_numpy()
    samples = np.minimum(dataset.segments.column("samples").to_numpy(), dataset.X.shape[2])
    with store.open_log(log_row) as log:
        times = log.times_ns()
    for i in positions:
        first = int(starts[i])
        yield i, times[first : first + int(samples[i])]
