"""Terrain over time: a hidden Markov model over the class probabilities of a run's
consecutive segments.

A run's terrain changes rarely, yet a classifier judges every window alone. `HMMSmoother`
treats the true terrain of consecutive segments (of one run, in time order) as a Markov
chain and the classifier's probabilities as its observations:

- **Transitions** are fitted on the training runs' labels: `counts[i, j]` is how often a
  segment of class i is followed by one of class j in the same run, and row i of the
  transition matrix is `(counts[i] + alpha) / (counts[i].sum() + K * alpha)` (a symmetric
  Dirichlet prior, add-alpha). `stay_probability` is the mean of its diagonal weighted by
  the class priors: how likely the next segment keeps the terrain.
- **Class priors** are the training labels' frequencies, with the same add-alpha.
- **Emissions**: the classifier's (calibrated) probability of each class divided by the
  class prior: by Bayes' rule a scaled likelihood p(x | class), so the chain's own prior is
  not counted twice. With `weight` w < 1 the log emissions are multiplied by w (tempered):
  neighbouring windows overlap and share their terrain's quirks, so they are not the
  independent observations an HMM assumes, and a short stretch of confidently wrong
  windows would otherwise outweigh the transition prior and carve itself out of the run;
  w is about the share of windows that count as independent evidence. With `floor` e > 0
  the probabilities are first mixed with the uniform, (1 - e) p + e / K, which bounds what
  one window weighs.
- `filter(p)`: forward filtering, p(class_t | segments 1..t), for online use (each segment's
  answer uses only the segments before it); `smooth(p)`: forward-backward, p(class_t | all
  segments of the run), offline.

Everything runs in log space (log-sum-exp with the maximum taken out), so a run of
thousands of segments with probabilities near 0 neither underflows nor gives NaN. A class
whose probability is 0 in an observation has log-emission -inf there; every row keeps at
least one finite entry (probabilities are clipped at `FLOOR`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["FLOOR", "MODES", "HMMSmoother", "chains"]

F64 = npt.NDArray[np.float64]
FLOOR = 1e-300  # the least probability an emission is taken to have
MODES = ("none", "hmm", "hmm-online")  # `train --smooth`: none, forward-backward, forward only


def _logsumexp(a: F64, axis: int) -> F64:
    peak = np.max(a, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        out: F64 = np.log(np.sum(np.exp(a - peak), axis=axis, keepdims=True)) + peak
    return np.squeeze(out, axis=axis)


def _normalise_log(a: F64) -> F64:
    out: F64 = a - _logsumexp(a, axis=-1)[..., None]
    return out


class HMMSmoother:
    """An HMM over consecutive segments' class probabilities (see the module)."""

    def __init__(
        self, n_classes: int, alpha: float = 1.0, floor: float = 0.0, weight: float = 1.0
    ) -> None:
        if n_classes < 1:
            raise ValueError(f"HMMSmoother: n_classes {n_classes}: need at least 1")
        if not alpha > 0:
            raise ValueError(f"HMMSmoother: alpha {alpha}: must be > 0")
        if not 0.0 <= floor < 1.0:
            raise ValueError(f"HMMSmoother: floor {floor}: must be in [0, 1)")
        if not 0.0 < weight <= 1.0:
            raise ValueError(f"HMMSmoother: weight {weight}: must be in (0, 1]")
        self.weight = float(weight)
        self.n_classes = int(n_classes)
        self.alpha = float(alpha)
        self.floor = float(floor)

    def fit(self, sequences: Iterable[npt.ArrayLike]) -> HMMSmoother:
        """Count class changes between consecutive segments of every sequence (one run's
        label codes in time order) and the classes' frequencies."""
        k = self.n_classes
        counts = np.zeros((k, k))
        seen = np.zeros(k)
        for sequence in sequences:
            codes = np.asarray(sequence, dtype=np.int64)
            if codes.size and (codes.min() < 0 or codes.max() >= k):
                raise ValueError(f"HMMSmoother.fit: label codes outside 0..{k - 1}")
            np.add.at(seen, codes, 1)
            if codes.size > 1:
                np.add.at(counts, (codes[:-1], codes[1:]), 1)
        self.counts_ = counts
        rows = counts + self.alpha
        self.transition_ = rows / rows.sum(axis=1, keepdims=True)
        prior = seen + self.alpha
        self.prior_ = prior / prior.sum()
        return self

    @property
    def stay_probability(self) -> float:
        """The chance the next segment keeps the terrain: the transition matrix's diagonal
        averaged with the class priors as weights."""
        return float(np.sum(self.prior_ * np.diag(self.transition_)))

    def _log_emissions(self, proba: npt.ArrayLike) -> F64:
        p = np.asarray(proba, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != self.n_classes:
            raise ValueError(
                f"HMMSmoother: probabilities of shape {p.shape}, expected (segments, "
                f"{self.n_classes})"
            )
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError("HMMSmoother: probabilities must be finite and non-negative")
        if self.floor:
            p = (1.0 - self.floor) * p + self.floor / self.n_classes
        out: F64 = self.weight * (np.log(np.clip(p, FLOOR, None)) - np.log(self.prior_))
        return out

    def _forward(self, emissions: F64) -> F64:
        """log p(class_t | observations 1..t), normalised per step."""
        log_a = np.log(self.transition_)
        out = np.empty_like(emissions)
        if len(emissions) == 0:
            return out
        out[0] = _normalise_log(np.log(self.prior_) + emissions[0])
        for t in range(1, len(emissions)):
            predicted = _logsumexp(out[t - 1][:, None] + log_a, axis=0)
            out[t] = _normalise_log(predicted + emissions[t])
        return out

    def filter(self, proba: npt.ArrayLike) -> F64:
        """Forward filtering: each segment's class probabilities given it and the segments
        before it (online), shape (segments, classes)."""
        self._check_fitted()
        out: F64 = np.exp(self._forward(self._log_emissions(proba)))
        return out

    def smooth(self, proba: npt.ArrayLike) -> F64:
        """Forward-backward: each segment's class probabilities given every segment of the
        sequence (offline), shape (segments, classes)."""
        self._check_fitted()
        emissions = self._log_emissions(proba)
        forward = self._forward(emissions)
        log_a = np.log(self.transition_)
        backward = np.zeros_like(emissions)
        for t in range(len(emissions) - 2, -1, -1):
            backward[t] = _normalise_log(
                _logsumexp(log_a + (emissions[t + 1] + backward[t + 1])[None, :], axis=1)
            )
        out: F64 = np.exp(_normalise_log(forward + backward))
        return out

    def apply(self, proba: npt.ArrayLike, mode: str) -> F64:
        """`smooth` for mode "hmm", `filter` for "hmm-online"."""
        if mode == "hmm":
            return self.smooth(proba)
        if mode == "hmm-online":
            return self.filter(proba)
        raise ValueError(f"HMMSmoother: unknown mode {mode!r}; expected hmm or hmm-online")

    def _check_fitted(self) -> None:
        if not hasattr(self, "transition_"):
            raise ValueError("HMMSmoother: call fit(sequences) first")

    def as_json(self) -> dict[str, Any]:
        """What a run records of the fitted smoother."""
        self._check_fitted()
        return {
            "alpha": self.alpha,
            "floor": self.floor,
            "weight": self.weight,
            "transition": self.transition_.tolist(),
            "prior": self.prior_.tolist(),
            "counts": self.counts_.tolist(),
            "stay_probability": self.stay_probability,
        }

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> HMMSmoother:
        prior = np.asarray(raw["prior"], dtype=np.float64)
        out = cls(
            len(prior),
            float(raw["alpha"]),
            float(raw.get("floor", 0.0)),
            float(raw.get("weight", 1.0)),
        )
        out.transition_ = np.asarray(raw["transition"], dtype=np.float64)
        out.prior_ = prior
        out.counts_ = np.asarray(raw["counts"], dtype=np.float64)
        return out


def chains(logs: npt.ArrayLike, starts: npt.ArrayLike) -> list[npt.NDArray[np.int64]]:
    """Positions of the segments of each log in time order (one chain per log, logs in
    first-seen order): the sequences `HMMSmoother` fits and smooths."""
    log_of = np.asarray(logs)
    start = np.asarray(starts)
    order = np.lexsort((start, log_of))
    out: list[npt.NDArray[np.int64]] = []
    if len(order) == 0:
        return out
    ordered = log_of[order]
    cuts = np.flatnonzero(ordered[1:] != ordered[:-1]) + 1
    for part in np.split(order, cuts):
        out.append(part.astype(np.int64))
    return out
