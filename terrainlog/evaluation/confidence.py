"""Calibration and smoothing of a run's out-of-fold predictions, every choice on inner folds.

`train --calibrate METHOD --smooth MODE` fits, besides the outer folds, one model per pair
of folds {f, g} on every other fold. For outer fold f, the pairs (f, g) give out-of-fold
predictions of its whole training part (fold g predicted by the model that saw neither f
nor g): the inner folds. With k folds that is k (k - 1) / 2 more fits.

For outer fold f:

- the calibrator (`terrainlog.models.calibration.Calibrator`) is fitted on the inner
  predictions of f's training part, then applied to fold f's test predictions;
- the smoother (`terrainlog.models.smoothing.HMMSmoother`) takes its Dirichlet `alpha` and
  its emission `weight` from `CHOICES` (`ALPHAS` x `WEIGHTS`): for each inner fold g,
  transitions are fitted on the labels of the runs in neither f nor g, g's calibrated
  inner probabilities are smoothed run by run, and the pair with the most inner segments
  right wins (ties: the larger alpha, then the larger weight: the weaker smoothing). Then
  transitions are fitted on all of f's training runs with that pair and fold f's runs are
  smoothed, each run's segments in time order.

The final model's calibrator is fitted on the outer out-of-fold predictions of every
segment (out of fold for the final model too), its smoother's (alpha, weight) is the pair
whose outer out-of-fold smoothing is best, and its transitions come from every run's labels.
Scores, ECE (`terrainlog.evaluation.calibration`) and switch delays
(`terrainlog.evaluation.transitions`) are over the scored segments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.evaluation.calibration import BINS, expected_calibration_error
from terrainlog.evaluation.metrics import score
from terrainlog.evaluation.transitions import switch_delays

__all__ = ["ALPHAS", "CHOICES", "WEIGHTS", "Adjusted", "InnerPredictions", "calibrate_and_smooth"]

ALPHAS = (0.1, 1.0, 10.0, 100.0)
WEIGHTS = (1.0, 0.3, 0.1, 0.03)  # the emissions' exponent (`HMMSmoother.weight`)
CHOICES = tuple((a, w) for a in ALPHAS for w in WEIGHTS)  # chosen on inner folds
MAX_SWITCHES = 200  # switch delays recorded per run
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class InnerPredictions:
    """An inner fit's predictions: the segments of its two left-out folds."""

    positions: I64
    log_scores: F64


@dataclass
class Adjusted:
    calibrated: F64 | None  # calibrated confidence of every segment's predicted class
    smoothed: I64 | None  # smoothed predicted class codes
    smoothed_confidence: F64 | None
    calibration: dict[str, Any] | None  # what the run records (metrics JSON)
    smoothing: dict[str, Any] | None


def _softmax(z: F64) -> F64:
    from terrainlog.models.calibration import softmax_rows

    return softmax_rows(z)


def _inner_scores(
    f: int, folds: I64, inner: dict[tuple[int, int], InnerPredictions], k: int
) -> F64:
    """(segments, classes) log scores of fold f's training part from the pair fits; NaN
    rows where none predicted them (and for fold f itself)."""
    out = np.full((len(folds), k), np.nan)
    for pair, part in inner.items():
        if f not in pair or len(part.positions) == 0:
            continue
        g = pair[1] if pair[0] == f else pair[0]
        take = folds[part.positions] == g
        out[part.positions[take]] = part.log_scores[take]
    return out


def _rows(scores: F64) -> npt.NDArray[np.bool_]:
    return np.asarray(~np.isnan(scores).any(axis=1))


def _sub(chains: list[I64], mask: npt.NDArray[np.bool_]) -> list[I64]:
    return [c[mask[c]] for c in chains if mask[c].any()]


class _Probabilities:
    """Raw or calibrated class probabilities from log scores."""

    def __init__(self, calibrator: Any) -> None:
        self.calibrator = calibrator

    def __call__(self, z: F64) -> F64:
        if self.calibrator is None:
            return _softmax(z)
        out: F64 = self.calibrator.probabilities(z)
        return out


def _fit_calibrator(method: str, z: F64, y: I64) -> Any:
    from terrainlog.models.calibration import Calibrator

    if method == "none" or len(y) == 0:
        return None
    try:
        return Calibrator(method).fit(z, y)
    except ValueError:  # no segment whose true class the models knew
        return None


@dataclass(frozen=True)
class _Runs:
    """The segments' labels, folds and runs (chains of positions in time order)."""

    y: I64
    folds: I64
    chains: list[I64]
    mode: str  # hmm or hmm-online
    k: int

    def smooth_into(
        self,
        out: F64,
        proba: F64,
        *,
        only: npt.NDArray[np.bool_],
        train: Any,
        choice: tuple[float, float],
    ) -> None:
        """Smooth `proba` at the `only` positions run by run into `out`, with transitions
        fitted on the labels of the `train` positions' runs; `choice`: (alpha, weight)."""
        from terrainlog.models.smoothing import HMMSmoother

        alpha, weight = choice
        hmm = HMMSmoother(self.k, alpha, weight=weight)
        hmm.fit(self.y[c] for c in _sub(self.chains, train))
        for chain in _sub(self.chains, only):
            out[chain] = hmm.apply(proba[chain], self.mode)


def _key(choice: tuple[float, float]) -> str:
    return f"alpha {choice[0]:g} weight {choice[1]:g}"


def _choose(
    runs: _Runs, f: int, inner_scores: F64, probabilities: _Probabilities
) -> tuple[tuple[float, float], dict[str, int]]:
    """The (alpha, weight) of `CHOICES` with the most inner segments right after smoothing."""
    folds, y = runs.folds, runs.y
    have = _rows(inner_scores)
    proba = np.zeros_like(inner_scores)
    proba[have] = probabilities(inner_scores[have])
    right: dict[str, int] = {}
    for choice in CHOICES:
        total = 0
        for g in sorted(set(folds[have].tolist())):
            held = have & (folds == g)
            smoothed = np.zeros_like(proba)
            train = (folds != f) & (folds != g)
            runs.smooth_into(smoothed, proba, only=held, train=train, choice=choice)
            total += int((smoothed[held].argmax(axis=1) == y[held]).sum())
        right[_key(choice)] = total
    best = max(CHOICES, key=lambda c: (right[_key(c)], c[0], c[1]))
    return best, right


def calibrate_and_smooth(
    *,
    y: I64,
    folds: I64,
    predicted: I64,
    log_scores: F64,
    scored: npt.NDArray[np.bool_],
    inner: dict[tuple[int, int], InnerPredictions],
    chains: list[I64],
    chain_names: list[str],
    classes: tuple[str, ...],
    calibrate: str,
    smooth: str,
) -> Adjusted:
    """Calibrated confidences and smoothed predictions of the outer folds, and the final
    model's calibrator and smoother (see the module)."""
    k = len(classes)
    n = len(y)
    outer = sorted(set(folds.tolist()))
    proba = np.zeros((n, k))
    fold_probabilities: dict[int, _Probabilities] = {}
    fold_calibration = []
    for f in outer:
        inner_f = _inner_scores(f, folds, inner, k)
        have = _rows(inner_f)
        calibrator = _fit_calibrator(calibrate, inner_f[have], y[have])
        fold_probabilities[f] = _Probabilities(calibrator)
        test = folds == f
        proba[test] = fold_probabilities[f](log_scores[test])
        if calibrate != "none":
            entry: dict[str, Any] = {"fold": f, "inner_segments": int(have.sum())}
            if calibrator is not None and calibrator.method == "temperature":
                entry["temperature"] = calibrator.params["temperature"]
            fold_calibration.append(entry)
    rows = np.arange(n)
    raw_confidence = np.exp(log_scores[rows, predicted])
    calibrated = proba[rows, predicted]
    right = predicted == y
    calibration = None
    if calibrate != "none":
        other = "isotonic" if calibrate == "temperature" else "temperature"
        alternative = np.zeros(n)  # the other method on the same inner folds, for comparison
        for f in outer:
            inner_f = _inner_scores(f, folds, inner, k)
            have = _rows(inner_f)
            test = folds == f
            alternative[test] = _Probabilities(_fit_calibrator(other, inner_f[have], y[have]))(
                log_scores[test]
            )[np.arange(int(test.sum())), predicted[test]]
        final = _fit_calibrator(calibrate, log_scores[scored], y[scored])
        calibration = {
            "method": calibrate,
            "bins": BINS,
            "ece_before": expected_calibration_error(raw_confidence[scored], right[scored]),
            "ece_after": expected_calibration_error(calibrated[scored], right[scored]),
            "ece_other": {other: expected_calibration_error(alternative[scored], right[scored])},
            "folds": fold_calibration,
            "final": None if final is None else final.as_json(),
        }
    smoothing = None
    smoothed = smoothed_confidence = None
    if smooth != "none":
        runs = _Runs(y, folds, chains, smooth, k)
        smoothed_proba = np.zeros((n, k))
        fold_choice: list[tuple[float, float]] = []
        inner_right = []
        for f in outer:
            inner_f = _inner_scores(f, folds, inner, k)
            choice, counts = _choose(runs, f, inner_f, fold_probabilities[f])
            fold_choice.append(choice)
            inner_right.append(counts)
            test = folds == f
            runs.smooth_into(smoothed_proba, proba, only=test, train=~test, choice=choice)
        smoothed = np.asarray(smoothed_proba.argmax(axis=1), dtype=np.int64)
        smoothed_confidence = smoothed_proba[rows, smoothed]
        online = None
        if smooth == "hmm":  # the same alphas, forward only: what an online use would see
            filtered = np.zeros((n, k))
            forward = _Runs(y, folds, chains, "hmm-online", k)
            for f, choice in zip(outer, fold_choice, strict=True):
                test = folds == f
                forward.smooth_into(filtered, proba, only=test, train=~test, choice=choice)
            online = np.asarray(filtered.argmax(axis=1), dtype=np.int64)
        smoothing = _smoothing_record(
            runs,
            predicted=predicted,
            smoothed=smoothed,
            proba=proba,
            scored=scored,
            chain_names=chain_names,
            classes=classes,
            fold_choice=fold_choice,
            inner_right=inner_right,
            online=online,
        )
    return Adjusted(
        calibrated if calibrate != "none" else None,
        smoothed,
        smoothed_confidence,
        calibration,
        smoothing,
    )


def _smoothing_record(
    runs: _Runs,
    *,
    predicted: I64,
    smoothed: I64,
    proba: F64,
    scored: npt.NDArray[np.bool_],
    chain_names: list[str],
    classes: tuple[str, ...],
    fold_choice: list[tuple[float, float]],
    inner_right: list[dict[str, int]],
    online: I64 | None = None,
) -> dict[str, Any]:
    """What the run records of its smoothing: scores before and after, per fold, the
    alphas chosen, the final smoother and every change of terrain's switch delays."""
    from terrainlog.models.smoothing import HMMSmoother

    y, folds, chains, k = runs.y, runs.folds, runs.chains, runs.k
    outer = sorted(set(folds.tolist()))
    after = score(y[scored], smoothed[scored], classes)
    before = score(y[scored], predicted[scored], classes)
    fold_accuracy = []
    for f in outer:
        part = scored & (folds == f)
        if part.any():
            fold_accuracy.append(float((smoothed[part] == y[part]).mean()))
    # The final smoother: the pair whose outer out-of-fold smoothing is best.
    outer_right: dict[str, int] = {}
    for choice in CHOICES:
        trial = np.zeros_like(proba)
        for f in outer:
            test = folds == f
            runs.smooth_into(trial, proba, only=test, train=~test, choice=choice)
        outer_right[_key(choice)] = int((trial[scored].argmax(axis=1) == y[scored]).sum())
    best = max(CHOICES, key=lambda c: (outer_right[_key(c)], c[0], c[1]))
    final = HMMSmoother(k, best[0], weight=best[1]).fit(y[c] for c in chains)
    switches: list[dict[str, Any]] = []
    for chain, name in zip(chains, chain_names, strict=True):
        kept = chain[scored[chain]]
        raw = switch_delays(y[kept], predicted[kept])
        done = switch_delays(y[kept], smoothed[kept])
        forward = switch_delays(y[kept], online[kept]) if online is not None else raw
        for change, after_smoothing, after_filter in zip(raw, done, forward, strict=True):
            if len(switches) >= MAX_SWITCHES:
                break
            entry = {
                "log": name,
                "position": change.position,
                "from": classes[change.before],
                "to": classes[change.after],
                "length": change.length,
                "delay_raw": change.delay,
                "delay_smoothed": after_smoothing.delay,
            }
            if online is not None:
                entry["delay_online"] = after_filter.delay
            switches.append(entry)
    extra: dict[str, Any] = {}
    if online is not None:
        online_score = score(y[scored], online[scored], classes)
        extra["online"] = {"accuracy": online_score.accuracy, "macro_f1": online_score.macro_f1}
    return {
        **extra,
        "mode": runs.mode,
        "accuracy_before": before.accuracy,
        "macro_f1_before": before.macro_f1,
        "accuracy": after.accuracy,
        "macro_f1": after.macro_f1,
        "metrics": after.as_json(),
        "fold_accuracy": fold_accuracy,
        "fold_alpha": [c[0] for c in fold_choice],
        "fold_weight": [c[1] for c in fold_choice],
        "inner_right": inner_right,
        "alphas": list(ALPHAS),
        "weights": list(WEIGHTS),
        "final": final.as_json(),
        "switches": switches,
    }
