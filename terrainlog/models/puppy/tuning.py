"""CMA-ES over a per-step classifier's parameters, scored on inner folds only (seed 004, II-E).

The search runs Hansen's CMA-ES (the `cma` package) in a box [0, 10]^M, one coordinate per
parameter of the estimator's `tunable()` space, mapped linearly or on a log scale onto the
parameter's range (integers rounded). It starts at the estimator's current values with step
size 2.5, draws lambda = floor(4 + 3 ln M) candidates per generation (the seed's rule), and
scores each by the share of labelled steps classified wrongly, averaged over inner folds of
the training segments grouped by run: no test segment of an outer fold is ever seen.
A generation's candidates are independent trials of the engine the search is given or runs
under (`terrainlog.engine.current_engine`: Ray tasks inside `train --engine ray`; Ray Tune
trials from a `RayEngine(search="tune")` on the driver), else of `n_jobs` local processes;
the losses come back in the candidates' order, so every engine gives the same search.

Reproducible and resumable: the strategy's seed comes from the estimator's `random_state`,
and with `search_log` set (a directory) every finished generation is written to a JSON file
named for the estimator and its training data. A search started again on the same data
replays the logged generations (asking the strategy again must give the logged candidates,
else the log is refused) and goes on from the last one, so a killed search continues where
it stopped and ends where an uninterrupted one would have; asked for more generations, it
extends the same log.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.engine import Engine, LocalEngine, current_engine
from terrainlog.errors import TerrainlogError

__all__ = [
    "SearchLogError",
    "SearchSpace",
    "cma_search",
    "inner_folds",
    "population_size",
    "tune_on_inner_folds",
]

F64 = npt.NDArray[np.float64]
BOX = 10.0
SIGMA0 = 2.5
LOG_FORMAT = "terrainlog-cma-search/1"


class SearchLogError(TerrainlogError):
    """A search log cannot be resumed: names the file and what does not match."""


def population_size(dims: int) -> int:
    """The seed's lambda = floor(4 + 3 ln M) for M parameters."""
    return math.floor(4 + 3 * math.log(dims))


@dataclass(frozen=True)
class SearchSpace:
    """Parameters with their (low, high, log scale, integer) ranges."""

    names: tuple[str, ...]
    ranges: tuple[tuple[float, float, bool, bool], ...]

    @classmethod
    def of(cls, estimator: Any) -> SearchSpace:
        params = estimator.get_params()
        names, ranges = [], []
        for name, (low, high, log) in sorted(estimator.tunable().items()):
            integer = isinstance(params[name], int) and not isinstance(params[name], bool)
            names.append(name)
            ranges.append((float(low), float(high), bool(log), integer))
        return cls(tuple(names), tuple(ranges))

    def decode(self, z: F64) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, value, (low, high, log, integer) in zip(self.names, z, self.ranges, strict=True):
            share = min(max(float(value) / BOX, 0.0), 1.0)
            if log:
                number = math.exp(math.log(low) + share * (math.log(high) - math.log(low)))
            else:
                number = low + share * (high - low)
            out[name] = round(number) if integer else number
        return out

    def encode(self, params: dict[str, Any]) -> F64:
        z = []
        for name, (low, high, log, _integer) in zip(self.names, self.ranges, strict=True):
            value = min(max(float(params[name]), low), high)
            if log:
                share = (math.log(value) - math.log(low)) / (math.log(high) - math.log(low))
            else:
                share = (value - low) / (high - low)
            z.append(BOX * share)
        return np.asarray(z)

    def as_json(self) -> list[list[Any]]:
        return [[n, *r] for n, r in zip(self.names, self.ranges, strict=True)]


def cma_search(
    objective: Callable[[dict[str, Any]], float],
    space: SearchSpace,
    start: dict[str, Any],
    *,
    generations: int,
    seed: int,
    log_path: Path | None = None,
    n_jobs: int = 1,
    data_key: str = "",
    engine: Engine | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(best parameters, the generations: candidates and losses) of a CMA-ES search; each
    generation's candidates are trials of `engine` (default: the current engine, else
    `n_jobs` local processes)."""
    import warnings

    with warnings.catch_warnings():  # cma says matplotlib is missing: plots are not needed
        warnings.simplefilter("ignore", UserWarning)
        import cma  # type: ignore[import-untyped,unused-ignore]

    popsize = population_size(len(space.names))
    x0 = space.encode(start)
    header = {
        "format": LOG_FORMAT,
        "space": space.as_json(),
        "seed": seed,
        "popsize": popsize,
        "x0": x0.tolist(),
        "data": data_key,
    }
    options = {
        "seed": seed,
        "popsize": popsize,
        "bounds": [0.0, BOX],
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
    }
    es = cma.CMAEvolutionStrategy(x0.tolist(), SIGMA0, options)
    history = _replay(es, log_path, header) if log_path else []
    while len(history) < generations:
        candidates = [np.asarray(c, dtype=np.float64) for c in es.ask()]
        losses = _evaluate(objective, [space.decode(c) for c in candidates], n_jobs, engine)
        es.tell([c.tolist() for c in candidates], losses)
        history.append({"candidates": [c.tolist() for c in candidates], "losses": losses})
        if log_path:
            _write_log(log_path, header, history)
    best = min(
        (
            (loss, cand)
            for g in history
            for loss, cand in zip(g["losses"], g["candidates"], strict=True)
        ),
        key=lambda pair: pair[0],
    )
    return space.decode(np.asarray(best[1])), history


def _evaluate(
    objective: Callable[[dict[str, Any]], float],
    candidates: list[dict[str, Any]],
    n_jobs: int,
    engine: Engine | None,
) -> list[float]:
    """The candidates' losses in their order, from the engine that runs them."""
    engine = engine or current_engine() or LocalEngine(n_jobs, start_method=None)
    return [float(x) for x in engine.trials(objective, candidates)]


def _replay(es: Any, path: Path, header: dict[str, Any]) -> list[dict[str, Any]]:
    """Tell the strategy the logged generations again; returns them."""
    if not path.exists():
        return []
    try:
        logged = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SearchLogError(f"{path}: not a readable search log: {exc}") from exc
    if not isinstance(logged, dict) or logged.get("header") != header:
        raise SearchLogError(
            f"{path}: the log is of another search (space, seed, start or data differ); "
            "remove it or give another search_log"
        )
    history: list[dict[str, Any]] = logged.get("generations", [])
    for number, generation in enumerate(history):
        asked = np.asarray(es.ask())
        if asked.shape != np.shape(generation["candidates"]) or not np.allclose(
            asked, generation["candidates"], rtol=0, atol=1e-9
        ):
            raise SearchLogError(
                f"{path}: generation {number} of the log is not what the strategy asks "
                "again; the log was written by another cma version or edited"
            )
        es.tell(asked.tolist(), [float(x) for x in generation["losses"]])
    return history


def _write_log(path: Path, header: dict[str, Any], history: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.with_name(f".{path.name}.{os.getpid()}")
    staging.write_text(json.dumps({"header": header, "generations": history}))
    staging.replace(path)


def inner_folds(groups: npt.NDArray[Any] | None, n: int, folds: int, seed: int) -> list[int]:
    """The inner fold of each of n training segments: whole groups (runs) per fold, in an
    order fixed by the seed; each segment its own group when there are no groups."""
    names = [str(g) for g in (groups if groups is not None else np.arange(n))]
    unique = sorted(set(names), key=lambda g: hashlib.sha256(f"{seed}|{g}".encode()).hexdigest())
    k = min(folds, len(unique))
    fold_of = {g: i % k for i, g in enumerate(unique)}
    return [fold_of[g] for g in names]


@dataclass
class _InnerObjective:
    """The mean inner-fold step error of an estimator with candidate parameters."""

    estimator: Any
    segments: F64
    labels: npt.NDArray[Any]
    steps: npt.NDArray[Any]
    valid: npt.NDArray[np.bool_]
    folds: npt.NDArray[np.int64]

    def __call__(self, params: dict[str, Any]) -> float:
        from sklearn.base import clone  # type: ignore[import-untyped,unused-ignore]

        errors = []
        for fold in sorted(set(self.folds.tolist())):
            test, train = self.folds == fold, self.folds != fold
            if len(set(self.labels[train].tolist())) < 2:
                continue
            model = clone(self.estimator).set_params(**params, cma_generations=0)
            try:
                model.fit(
                    self.segments[train],
                    self.labels[train],
                    step_labels=self.steps[train],
                    step_valid=self.valid[train],
                )
                predicted = model.predict_steps(self.segments[test])
            except (ValueError, np.linalg.LinAlgError):
                return 1.0
            keep = self.valid[test]
            errors.append(float(np.mean(predicted[keep] != self.steps[test][keep])))
        return float(np.mean(errors)) if errors else 1.0


def tune_on_inner_folds(
    estimator: Any,
    segments: F64,
    *,
    labels: npt.NDArray[Any],
    steps: npt.NDArray[Any],
    valid: npt.NDArray[np.bool_],
    groups: npt.NDArray[Any] | None,
) -> dict[str, Any]:
    """The parameters CMA-ES finds best on inner folds of these training segments."""
    from sklearn.utils import check_random_state  # type: ignore[import-untyped,unused-ignore]

    seed = int(check_random_state(estimator.random_state).randint(1, 2**31 - 1))
    folds = np.asarray(inner_folds(groups, len(labels), estimator.inner_folds, seed), np.int64)
    space = SearchSpace.of(estimator)
    key = _data_key(estimator, segments, labels, steps, valid, folds)
    log_path = None
    if estimator.search_log:
        log_path = Path(estimator.search_log) / f"{type(estimator).__name__}-{key[:20]}.json"
    objective = _InnerObjective(estimator, segments, labels, steps, valid, folds)
    best, _history = cma_search(
        objective,
        space,
        estimator.get_params(),
        generations=estimator.cma_generations,
        seed=seed,
        log_path=log_path,
        n_jobs=estimator.n_jobs,
        data_key=key,
    )
    return best


def _data_key(estimator: Any, *arrays: npt.NDArray[Any]) -> str:
    digest = hashlib.sha256(type(estimator).__name__.encode())
    # not the generations: a search asked for more generations continues the same log
    skip = {"n_jobs", "search_log", "cma_generations"}
    params = {k: v for k, v in estimator.get_params().items() if k not in skip}
    digest.update(json.dumps(params, sort_keys=True, default=str).encode())
    for array in arrays:
        digest.update(str(array.shape).encode())
        digest.update(
            np.ascontiguousarray(array).tobytes()
            if array.dtype != object
            else repr(array.tolist()).encode()
        )
    return digest.hexdigest()
