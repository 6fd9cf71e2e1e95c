"""Per-log normalisation: each log's rows centred (and scaled) by that log's own statistics.

A new robot, user or sensor mounting shifts a row's offset (an IMU tilted: gravity on
another axis; a current sensor's bias) or its gain. Statistics of the training part cannot
undo that on a log they never saw; statistics of the log itself can, and need no labels:

- `centre`: every row of a segment minus the row's mean over all segments (and samples) of
  its log;
- `standard`: centred, then divided by the row's spread over the log's segments (a
  constant row keeps scale 1);
- `none` (the default): the rows as they come.

A log's statistics are those of its segments that the data holds: in `train`, the
dataset version's segments of that log (the windows of a windowed version; every fold, for
a log lies in one fold under a run-wise split), in `predict` the log's segments that it
predicts. They are computed again on every log; nothing is fitted, so a test log is
normalised by itself, never by the training logs.

It is a generic option of every pipeline, declared once (`declare.GENERIC_PARAMS`,
`--param per_log=centre|standard`): `train` normalises X before the folds see it and stamps
the final model with `per_log_` (saved in its skops or network file), and `predict` reads
that and normalises the logs it predicts the same way.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.models.declare import PER_LOG, PER_LOG_MODES

__all__ = ["PER_LOG", "PER_LOG_MODES", "model_mode", "normalise_logs", "settings_mode"]

_FLOOR = 1e-12


def settings_mode(settings: Mapping[str, Any]) -> str:
    """The per-log mode of a pipeline's settings (none when not given)."""
    mode = str(settings.get(PER_LOG, "none"))
    if mode not in PER_LOG_MODES:
        raise ValueError(f"{PER_LOG} must be one of {', '.join(PER_LOG_MODES)}, got {mode!r}")
    return mode


def model_mode(model: Any) -> str:
    """The per-log mode a fitted model was trained with (`per_log_`; none without one)."""
    mode = str(getattr(model, f"{PER_LOG}_", "none"))
    return mode if mode in PER_LOG_MODES else "none"


def normalise_logs(
    X: npt.NDArray[np.floating], logs: npt.ArrayLike, mode: str
) -> npt.NDArray[np.floating]:
    """X (segments, rows, samples) with each log's rows centred (`centre`) or standardised
    (`standard`) by the mean and spread over that log's segments; `logs` names each
    segment's log. NaN samples (a padded version's tails) are left out of the statistics
    and stay NaN. `none` gives X itself."""
    if mode not in PER_LOG_MODES:
        raise ValueError(f"{PER_LOG} must be one of {', '.join(PER_LOG_MODES)}, got {mode!r}")
    ids = np.asarray(logs)
    if ids.shape != (len(X),):
        raise ValueError(f"{len(X)} segments but {ids.size} log ids")
    if mode == "none" or len(X) == 0:
        return X
    out = np.empty_like(X)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a row with no finite sample
        for log in np.unique(ids):
            where = np.flatnonzero(ids == log)
            part = np.asarray(X[where], dtype=np.float64)
            mean = np.nan_to_num(np.nanmean(part, axis=(0, 2)))
            part = part - mean[None, :, None]
            if mode == "standard":
                spread = np.nan_to_num(np.nanstd(part, axis=(0, 2)))
                floor = _FLOOR * np.maximum(np.abs(mean), 1.0)
                part = part / np.where(spread > floor, spread, 1.0)[None, :, None]
            out[where] = part
    return out
