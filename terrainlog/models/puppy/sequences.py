"""Sequences of different lengths in one X: a NaN tail marks where a shorter one ends.

A per-step classifier takes X (segments, channels, samples). Whole runs differ in length, so
a batch of them is padded at the end to the longest: every row NaN from a sequence's end on
(`pad_sequences` does this). `as_sequences` reads such an X back as zero-filled values and
the length of each sequence; a NaN before a sequence's end, or on only some rows, is an
error, as is infinity. A sequence's state runs forward from its first step, so the steps
past its end never reach the steps before it; they are left out of training, of SFA's
moments and of a segment's score, which is what keeps the padding from leaving a trace.

`length_batches` groups sequences of similar length so that each batch is expanded only up
to its longest member, and bounds the memory of a batch's states.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sklearn.utils.validation import check_array  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.segments import shaped_segments

__all__ = ["Sequences", "as_sequences", "length_batches", "pad_sequences", "real_steps"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bools = npt.NDArray[np.bool_]


def pad_sequences(sequences: Sequence[npt.ArrayLike]) -> F64:
    """(channels, samples_i) arrays as one X (n, channels, longest), NaN past each end."""
    arrays = [np.asarray(s, dtype=np.float64) for s in sequences]
    if not arrays:
        raise ValueError("no sequences to pad")
    rows = {a.shape[0] for a in arrays if a.ndim == 2}
    if len(rows) != 1 or any(a.ndim != 2 for a in arrays):
        raise ValueError("every sequence must be (channels, samples) with the same channels")
    longest = max(a.shape[1] for a in arrays)
    out = np.full((len(arrays), rows.pop(), longest), np.nan)
    for i, a in enumerate(arrays):
        out[i, :, : a.shape[1]] = a
    return out


class Sequences(NamedTuple):
    """X read as sequences."""

    values: F64  # (segments, channels, samples), 0 past each sequence's end
    lengths: I64  # the samples of each sequence
    flattened: bool  # X came as (segments, channels * samples)


def as_sequences(X: object, n_channels: int, who: str) -> Sequences:
    """X as float64 (segments, channels, samples) with its NaN tails set to 0, and the
    length of each sequence; a ValueError says what is wrong."""
    array: F64 = check_array(
        X, allow_nd=True, dtype=np.float64, ensure_all_finite="allow-nan", estimator=who
    )
    if np.isinf(array).any():
        raise ValueError(f"{who}: Input X contains infinity")
    segments = shaped_segments(array, n_channels, who)
    missing = np.isnan(segments)
    empty_step: Bools = np.asarray(missing.all(axis=1), dtype=bool)  # (segments, samples)
    real_after = np.cumsum(~empty_step[:, ::-1], axis=1)[:, ::-1] > 0
    lengths = real_after.sum(axis=1).astype(np.int64)
    if (lengths == 0).any():
        first = int(np.flatnonzero(lengths == 0)[0])
        raise ValueError(f"{who}: Input X contains NaN only: segment {first} has no sample")
    inside = missing & real_after[:, None, :]
    if inside.any():
        first = int(np.flatnonzero(inside.any(axis=(1, 2)))[0])
        raise ValueError(
            f"{who}: Input X contains NaN inside segment {first}; only a NaN tail on every "
            "row may mark the end of a shorter sequence"
        )
    filled = np.where(missing, 0.0, segments)
    return Sequences(filled, lengths, array.ndim == 2)


def real_steps(lengths: I64, samples: int) -> Bools:
    """(sequences, samples): the steps before each sequence's end."""
    out: Bools = np.arange(samples)[None, :] < lengths[:, None]
    return out


def length_batches(lengths: I64, bytes_per_step: int, budget: int) -> Iterator[I64]:
    """Positions of the sequences in batches, longest first, each batch's members about
    as long as each other and its states (members x longest x bytes_per_step) in `budget`
    (a batch holds at least one sequence)."""
    order = np.argsort(-lengths, kind="stable")
    i = 0
    while i < len(order):
        longest = max(int(lengths[order[i]]), 1)
        size = max(budget // max(bytes_per_step * longest, 1), 1)
        yield order[i : i + size]
        i += size
