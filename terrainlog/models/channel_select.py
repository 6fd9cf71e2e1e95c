"""Channel-group selection on inner run-wise folds, for any pipeline.

X's rows are named "channel/field"; a channel group is every row of one canonical channel
(imu, leg_accel, taxels, wrench, joints, gnss, odometry, wheels, ... of
schemas/channels.yaml). `select_groups` chooses the groups a pipeline is fitted on, using
only the data it is given (in `train`, one outer fold's training part: the outer test fold
is never seen): the training runs are dealt into `folds` inner folds (whole runs, the runs
of each class spread over the folds), and a set of groups scores the pooled accuracy of the
pipeline fitted on the other inner folds and predicting each one.

- **forward** (the default): start from no group, add in each round the group whose
  addition scores best, stop at the first round in which no addition scores higher than the
  set so far. Chosen as the default because the groups that hurt often come in pairs that
  each carry the same nuisance (a hexapod's DGPS and odometry positions, which tell runs
  apart): dropping one of them alone gains nothing, so backward elimination stops at once,
  while forward selection never adds them. It is also the cheaper when few groups carry the
  class: a set of r groups out of G costs sum_{i=0..r} (G - i) subsets.
- **backward**: start from every group, drop in each round the group whose removal scores
  best, as long as the set without it scores at least as well (a tie drops: fewer groups).

Each subset costs `folds` fits; a subset is scored once (cached), so either method scores
at most G (G + 1) / 2 subsets. A subset whose rows the pipeline cannot take (its channel
requirement, `MissingChannelsError`) is skipped; if no subset is usable every group is kept.

`fit_selected` chooses, refits on every segment given with the chosen groups' rows and
marks the model (`restrict`) so that it takes X with all the original rows and reads its
own (`SegmentClassifier.input_channel_names_`): predict, report and calibration give it
the dataset version's rows as before.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.errors import TerrainlogError
from terrainlog.features.channels import MissingChannelsError

__all__ = [
    "METHODS",
    "Scored",
    "Selection",
    "SelectionError",
    "channel_groups",
    "fit_selected",
    "inner_folds",
    "restrict",
    "select_groups",
    "selection_lines",
    "selection_section",
]

METHODS = ("none", "forward", "backward")

Builder = Callable[[tuple[str, ...]], Any]
Fitter = Callable[[Any, Any, Any, Any], Any]


class SelectionError(TerrainlogError, ValueError):
    """Channel selection cannot run on this data (too few runs, an unknown method)."""


@dataclass(frozen=True)
class Scored:
    """One subset of groups and its inner pooled accuracy."""

    groups: tuple[str, ...]
    accuracy: float

    def as_json(self) -> dict[str, Any]:
        return {"groups": list(self.groups), "accuracy": self.accuracy}


@dataclass(frozen=True)
class Selection:
    """What `select_groups` chose: the groups kept (in X's order), those dropped, the kept
    set's inner accuracy, every subset scored in order, the inner folds and their runs."""

    method: str
    groups: tuple[str, ...]
    dropped: tuple[str, ...]
    accuracy: float
    tried: tuple[Scored, ...]
    folds: int
    runs: tuple[str, ...]
    note: str = ""

    def as_json(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "groups": list(self.groups),
            "dropped": list(self.dropped),
            "accuracy": self.accuracy,
            "tried": [s.as_json() for s in self.tried],
            "inner_folds": self.folds,
            "runs": list(self.runs),
            "note": self.note,
        }

    def describe(self) -> str:
        text = f"kept {', '.join(self.groups)}"
        if self.dropped:
            text += f"; dropped {', '.join(self.dropped)}"
        return (
            f"{text} ({self.method} selection, inner accuracy {self.accuracy:.3f} on "
            f"{self.folds} run-wise folds of {len(self.runs)} runs, {len(self.tried)} subsets)"
        )


def channel_groups(channel_names: Sequence[str]) -> dict[str, list[int]]:
    """{group: row positions}: the rows of each channel ("channel/field" -> channel), in
    the order the groups first appear."""
    out: dict[str, list[int]] = {}
    for i, name in enumerate(channel_names):
        out.setdefault(str(name).split("/", 1)[0], []).append(i)
    return out


def inner_folds(y: npt.ArrayLike, groups: npt.ArrayLike, folds: int, seed: int) -> npt.NDArray[Any]:
    """Each segment's inner fold: whole runs (`groups`) dealt into min(folds, runs) folds in
    turn, ordered by each run's most frequent class (runs of one class spread over the
    folds), in an order drawn from `seed` within a class."""
    labels, runs = np.asarray(y), np.asarray(groups).astype(str)
    names = sorted(set(runs.tolist()))
    if len(names) < 2:
        raise SelectionError(
            f"channel selection needs at least two runs to make inner folds of, got {len(names)}"
        )
    if folds < 2:
        raise SelectionError(f"channel selection needs at least 2 inner folds, got {folds}")
    k = min(folds, len(names))
    majority = []
    for name in names:
        values, counts = np.unique(labels[runs == name], return_counts=True)
        majority.append(str(values[np.argmax(counts)]))
    shuffled = np.random.default_rng(seed).permutation(len(names))
    order = sorted(shuffled.tolist(), key=lambda i: majority[i])
    fold_of = {names[i]: position % k for position, i in enumerate(order)}
    return np.asarray([fold_of[r] for r in runs.tolist()], dtype=np.int64)


def _default_fit(estimator: Any, X: Any, y: Any, groups: Any) -> Any:
    if "groups" in inspect.signature(estimator.fit).parameters:
        return estimator.fit(X, y, groups=groups)
    return estimator.fit(X, y)


def _score(
    build: Builder,
    fit: Fitter,
    data: tuple[npt.NDArray[Any], ...],
    names: tuple[str, ...],
    rows: list[int],
) -> float | None:
    """Pooled inner accuracy of the pipeline on `rows` of `data` (X, y, runs, inner folds);
    None when it cannot take them (channels it needs are missing, or its fit refuses them:
    AdaBoost, say, on rows that are constant)."""
    X, y, runs, folds = data
    subset = tuple(names[i] for i in rows)
    try:
        build(subset)
    except MissingChannelsError:
        return None
    right = total = 0
    for fold in sorted(set(folds.tolist())):
        test, train = folds == fold, folds != fold
        if len(set(y[train].tolist())) < 2:
            continue
        try:
            model = fit(build(subset), X[train][:, rows], y[train], runs[train])
        except ValueError:
            return None
        right += int((np.asarray(model.predict(X[test][:, rows])) == y[test]).sum())
        total += int(test.sum())
    return right / total if total else None


def select_groups(
    build: Builder,
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    groups: npt.ArrayLike,
    channel_names: Sequence[str],
    *,
    method: str = "forward",
    folds: int = 3,
    seed: int = 0,
    fit: Fitter | None = None,
    on_score: Callable[[Scored], None] | None = None,
) -> Selection:
    """Choose X's channel groups for the pipeline `build(row names)` makes, on inner
    run-wise folds of (X, y, groups) alone (see the module's doc). `fit(estimator, X, y,
    groups)` fits one (default: with the run ids where its fit takes them)."""
    if method not in METHODS or method == "none":
        raise SelectionError(f"channel selection {method!r}: expected forward or backward")
    data, labels, runs = np.asarray(X), np.asarray(y), np.asarray(groups)
    if data.ndim != 3 or data.shape[1] != len(channel_names):
        raise SelectionError(
            f"channel selection needs X shaped (segments, {len(channel_names)} rows, samples), "
            f"got {data.shape}"
        )
    names = tuple(str(n) for n in channel_names)
    rows_of = channel_groups(names)
    order = list(rows_of)
    inner = inner_folds(labels, runs, folds, seed)
    fitter = fit or _default_fit
    cache: dict[frozenset[str], float | None] = {}
    tried: list[Scored] = []

    def score(chosen: set[str]) -> float | None:
        key = frozenset(chosen)
        if key not in cache:
            rows = [i for g in order if g in chosen for i in rows_of[g]]
            cache[key] = _score(build, fitter, (data, labels, runs, inner), names, rows)
            if cache[key] is not None:
                found = Scored(tuple(g for g in order if g in chosen), float(cache[key] or 0.0))
                tried.append(found)
                if on_score:
                    on_score(found)
        return cache[key]

    if method == "forward":
        kept, best = _forward(order, score)
    else:
        kept, best = _backward(order, score)
    note = ""
    if best is None:
        kept, note = set(order), "no subset the pipeline can take scored; every group kept"
    chosen = tuple(g for g in order if g in kept)
    return Selection(
        method,
        chosen,
        tuple(g for g in order if g not in kept),
        float(best) if best is not None else float("nan"),
        tuple(tried),
        len(set(inner.tolist())),
        tuple(sorted(set(runs.astype(str).tolist()))),
        note,
    )


def _best(candidates: list[set[str]], score: Callable[[set[str]], float | None]) -> Any:
    """The first best-scoring candidate and its score, (None, None) when none scores."""
    found: tuple[set[str] | None, float | None] = (None, None)
    for candidate in candidates:
        value = score(candidate)
        if value is not None and (found[1] is None or value > found[1]):
            found = (candidate, value)
    return found


def _forward(
    order: list[str], score: Callable[[set[str]], float | None]
) -> tuple[set[str], float | None]:
    kept: set[str] = set()
    best: float | None = None
    while len(kept) < len(order):
        candidate, value = _best([kept | {g} for g in order if g not in kept], score)
        if candidate is None or (best is not None and value <= best):
            break
        kept, best = candidate, value
    return kept, best


def _backward(
    order: list[str], score: Callable[[set[str]], float | None]
) -> tuple[set[str], float | None]:
    kept = set(order)
    best = score(kept)
    while len(kept) > 1:
        candidate, value = _best([kept - {g} for g in order if g in kept], score)
        if candidate is None or (best is not None and value < best):
            break
        kept, best = candidate, value
    return kept, best


def restrict(model: Any, channel_names: Sequence[str]) -> Any:
    """Mark a model fitted on some of `channel_names`' rows (its own `channel_names`) to take
    X with all of them and read its own rows (`input_channel_names_`)."""
    given = tuple(str(n) for n in channel_names)
    missing = [n for n in model.channel_names if n not in given]
    if missing:
        raise ValueError(f"the model's rows {missing} are not among X's rows")
    if tuple(model.channel_names) != given:
        model.input_channel_names_ = given
    return model


def fit_selected(
    build: Builder,
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    groups: npt.ArrayLike,
    channel_names: Sequence[str],
    *,
    method: str = "forward",
    folds: int = 3,
    seed: int = 0,
    fit: Fitter | None = None,
) -> tuple[Any, Selection]:
    """`select_groups`, then the pipeline fitted on every segment given with the chosen
    groups' rows, taking X with all of `channel_names` (`restrict`)."""
    selection = select_groups(
        build, X, y, groups, channel_names, method=method, folds=folds, seed=seed, fit=fit
    )
    names = tuple(str(n) for n in channel_names)
    rows_of = channel_groups(names)
    rows = [i for g in selection.groups for i in rows_of[g]]
    data = np.asarray(X)
    model = (fit or _default_fit)(
        build(tuple(names[i] for i in rows)), data[:, rows], np.asarray(y), np.asarray(groups)
    )
    return restrict(model, names), selection


def selection_lines(record: Any) -> list[str]:
    """A run's recorded channel selection (train's `channel_selection`) in lines of text:
    the final model's groups, then each outer fold's; [] for a run without one."""
    if not isinstance(record, dict) or not isinstance(record.get("final"), dict):
        return []
    final = record["final"]
    lines = [
        f"channel groups ({record.get('method')} selection on {record.get('inner_folds')} "
        f"run-wise inner folds): final model {', '.join(final.get('groups', []))}"
        + (f" (dropped {', '.join(final['dropped'])})" if final.get("dropped") else "")
        + f", inner accuracy {float(final.get('accuracy', float('nan'))):.3f}"
    ]
    for fold in record.get("folds", []):
        lines.append(
            f"fold {fold.get('fold')}: {', '.join(fold.get('groups', []))} "
            f"(inner accuracy {float(fold.get('accuracy', float('nan'))):.3f}, "
            f"{len(fold.get('tried', []))} subsets scored)"
        )
    return lines


def selection_section(record: Any) -> tuple[str, list[str]]:
    """`selection_lines` as a report's HTML and markdown parts ('', [] without one)."""
    import html

    lines = selection_lines(record)
    if not lines:
        return "", []
    items = "".join(f"<li>{html.escape(line)}</li>" for line in lines[1:])
    body = f"<h3>Channel selection</h3><p>{html.escape(lines[0])}</p><ul>{items}</ul>"
    return body, ["", "Channel selection:", "", *[f"- {line}" for line in lines]]
