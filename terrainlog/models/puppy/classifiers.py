"""Puppy II's per-time-step terrain classifiers (seed 004): LR, leaky ELM, leaky ESN, RC-SFA
and SFA2.

Each takes X (segments, channels, samples) like every terrainlog pipeline, but classifies
every time step: a segment is a sequence (a long window or a whole run), its steps run
through a fading-memory expansion from a zero state, and a readout labels each step. The
inputs are first standardised per row and compressed by PCA to a share `pca_rate` of the
rows (the seed's reduction rate).

- supervised (`puppy-lr`, `puppy-elm`, `puppy-rc`): a ridge readout of the states trained on
  targets +1 for the step's terrain and -1 for the others; a step's class is the argmax.
- unsupervised (`puppy-rc-sfa`, `puppy-sfa2`): slow feature analysis of the reservoir's (or
  the quadratic expansion's) states, FastICA terrain cells, and a histogram readout by Bayes'
  rule (equations 8 and 9): labels only count the histograms.

`fit(X, y, groups=None, step_labels=None, step_valid=None)`: without `step_labels` every
step carries its segment's label; with them (segments, samples) each step has its own, and
`step_valid` marks the steps that have one. The first `washout` steps of each sequence (the
state forgetting its zero start) are neither trained on nor used for the segment's class.
`predict_steps(X)` gives every step's class, `step_scores(X)` the readout per step and class;
a segment's class (`predict`) is the argmax of its steps' mean score.

Sequences of different lengths (whole runs) share one X padded at the end with NaN on every
row (`terrainlog.models.puppy.sequences`): the steps past a sequence's end are neither
trained on nor part of its segment's score, and take the segment's class and mean score in
`predict_steps` and `step_scores`. A 3D X may have any number of samples once fitted (each
step is classified on its own); a flattened 2D X must have the fitted length. Parameters set to
`cma_generations > 0` are tuned by CMA-ES on inner folds of the training groups before the
final fit (`terrainlog.models.puppy.tuning`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from sklearn.preprocessing import LabelEncoder  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils import check_random_state  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import (  # type: ignore[import-untyped,unused-ignore]
    check_is_fitted,
    column_or_1d,
)

from terrainlog.errors import ModelInputError
from terrainlog.features.segments import check_n_features
from terrainlog.models.base import SegmentClassifier, check_labels, softmax_scores
from terrainlog.models.declare import Param, at_least, non_negative, positive, share
from terrainlog.models.puppy.dynamics import (
    InputMap,
    elm_states,
    leaky,
    quadratic,
    random_input_weights,
    random_reservoir,
    reservoir_states,
)
from terrainlog.models.puppy.sequences import as_sequences, length_batches, real_steps
from terrainlog.models.puppy.slow import CellHistograms, Moments, fit_cells, slow_projection

__all__ = [
    "PuppyELMClassifier",
    "PuppyLRClassifier",
    "PuppyRCClassifier",
    "PuppyRCSFAClassifier",
    "PuppySFA2Classifier",
    "StepClassifier",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bools = npt.NDArray[np.bool_]
_SEED = "seed of the random weights, the ICA and the CMA-ES search (train's --seed)"
_LEAK = "leak rate a of the low-pass x(n) = (1 - a) x(n-1) + a f(n), in (0, 1]"
_PCA = "share of the (standardised) input rows PCA keeps, in (0, 1]"
_WASHOUT = "first steps of each sequence neither trained on nor deciding its segment"
_CMA = "CMA-ES generations tuning the parameters on inner folds (0: no tuning)"
_INNER = "inner folds of the training runs that score CMA-ES candidates"
_LOG = "folder of resumable CMA-ES search logs (empty: none)"
_JOBS = "processes evaluating a generation's candidates"
_NODES = "hidden nodes"
_RADIUS = "spectral radius the reservoir matrix is scaled to"
_SCALING = "factor on the input weights (drawn from {-1, 0, 1})"
_RIDGE = "ridge penalty of the readout (relative to the mean state energy)"
_SLOW = "slow features kept, and so terrain cells"
_BINS = "histogram bins per terrain cell"
_BATCH_BYTES = 128 << 20  # states of a batch: long runs go several at a time
# Slow feature analysis keeps two (width, width) moment matrices and solves their eigenproblem:
# 4,096 states wide is 2 x 128 MB and seconds; SFA2's quadratic expansion of 195 rows would be
# 19,110 wide (2 x 2.9 GB and hours), so a wider one is refused with what to change.
MAX_SLOW_WIDTH = 4096
_ICA_STEPS = 20_000


@dataclass(eq=False, repr=False, kw_only=True)
class StepClassifier(SegmentClassifier):
    """Base of the per-step classifiers: inputs, expansion, masks, batching, tuning.

    A dataclass (as each pipeline below it: `eq=False, repr=False`, identity hashing and
    scikit-learn's repr kept), so that the parameters every pipeline shares are written
    once here and each pipeline's generated `__init__` takes exactly its parameters, which
    scikit-learn's `get_params` reads."""

    _tags: ClassVar[dict[str, Any]] = {"per_step": True}  # jobs pass step labels and score steps
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "leak_rate": Param(float, _LEAK, share),
        "pca_rate": Param(float, _PCA, share),
        "washout": Param(int, _WASHOUT, non_negative),
        "cma_generations": Param(int, _CMA, non_negative),
        "inner_folds": Param(int, _INNER, at_least(2)),
        "search_log": Param(str, _LOG),
        "n_jobs": Param(int, _JOBS, positive),
        "random_state": Param(int, _SEED),
    }

    channel_names: tuple[str, ...] = field(default=(), kw_only=False)
    leak_rate: float = 0.1
    pca_rate: float = 1.0
    washout: int = 25
    cma_generations: int = 0
    inner_folds: int = 3
    search_log: str = ""
    n_jobs: int = 1
    random_state: Any = 0

    # --- what subclasses define ---------------------------------------------------------
    def _init_weights(self, rng: np.random.RandomState, dims: int) -> None:
        """Draw the fixed random weights for `dims` inputs."""

    def _expand(self, u: F64) -> F64:
        """(sequences, steps, dims) inputs -> (sequences, steps, features) states."""
        raise NotImplementedError

    def _fit_readout(self, u: F64, lengths: I64, codes: npt.NDArray[np.int64], mask: Bools) -> None:
        raise NotImplementedError

    def _raw_scores(self, X: object) -> tuple[F64, I64]:
        """(the readout of every step and class (segments, samples, classes), NaN past a
        sequence's end; the length of each sequence)."""
        raise NotImplementedError

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        """{parameter: (low, high, log scale)} that CMA-ES searches."""
        return {"leak_rate": (0.01, 1.0, True), "pca_rate": (0.2, 1.0, False)}

    # --- checks -------------------------------------------------------------------------
    def _check_params(self) -> None:
        super()._check_params()
        if not 0 < self.leak_rate <= 1:
            raise ValueError(f"leak_rate must be in (0, 1], got {self.leak_rate!r}")
        if not 0 < self.pca_rate <= 1:
            raise ValueError(f"pca_rate must be in (0, 1], got {self.pca_rate!r}")
        if self.washout < 0 or self.cma_generations < 0:
            raise ValueError("washout and cma_generations must not be negative")
        if self.inner_folds < 2:
            raise ValueError(f"inner_folds must be at least 2, got {self.inner_folds}")

    # --- fitting ------------------------------------------------------------------------
    def fit(
        self,
        X: object,
        y: object,
        groups: object = None,
        step_labels: object = None,
        step_valid: object = None,
    ) -> StepClassifier:
        """Fit on X (segments, channels, samples), segment labels y and, where given, a
        label per step (`step_labels`, with `step_valid` marking the steps that have one)."""
        self._check_params()
        segments, lengths = self._sequences(X)
        labels = check_labels(y, len(segments), type(self).__name__)
        steps, valid = _step_targets(labels, segments.shape, step_labels, step_valid)
        real = real_steps(lengths, segments.shape[2])
        valid = valid & real
        if not valid.any():
            raise ValueError("no step has a label (step_valid is false everywhere)")
        runs = None if groups is None else np.asarray(column_or_1d(groups))
        if runs is not None and len(runs) != len(labels):
            raise ValueError(f"groups has {len(runs)} entries but y has {len(labels)}")
        if self.cma_generations > 0:
            from terrainlog.models.puppy.tuning import tune_on_inner_folds

            padded = np.where(real[:, None, :], segments, np.nan)  # the inner fits see ends
            best = tune_on_inner_folds(
                self, padded, labels=labels, steps=steps, valid=valid, groups=runs
            )
            self.set_params(**best)
            self.tuned_params_ = best
        self.n_features_in_ = segments.shape[1] * segments.shape[2]
        self.n_timepoints_ = segments.shape[2]
        encoder = LabelEncoder().fit(np.concatenate([labels, steps[valid]]))
        self.classes_ = encoder.classes_
        codes = np.zeros(steps.shape, dtype=np.int64)
        codes[valid] = encoder.transform(steps[valid])
        mask = valid & self._decisive(lengths, segments.shape[2])
        if not mask.any():
            mask = valid
        u = segments.transpose(0, 2, 1)
        rng = check_random_state(self.random_state)
        inputs = InputMap.fit(u[mask], self.pca_rate)
        self.input_mean_, self.input_scale_ = inputs.mean, inputs.scale
        self.input_components_ = inputs.components
        self._init_weights(rng, inputs.dims)
        self.model_ = None  # the readout lives in attributes of the estimator itself
        self._fit_readout(u, lengths, codes, mask)
        return self

    def _sequences(self, X: object) -> tuple[F64, I64]:
        """X zero-filled past each sequence's end, and the sequences' lengths."""
        read = as_sequences(X, len(self.channel_names), type(self).__name__)
        return read.values, read.lengths

    def _segments(self, X: object) -> F64:
        return self._sequences(X)[0]

    def _checked_sequences(self, X: object) -> tuple[F64, I64]:
        """As `_sequences`, on a fitted estimator; a 2D X must have the fitted length."""
        check_is_fitted(self)
        read = as_sequences(X, len(self.channel_names), type(self).__name__)
        if read.flattened:
            check_n_features(read.values, self.n_features_in_, type(self).__name__)
        return read.values, read.lengths

    def _checked(self, X: object) -> F64:
        return self._checked_sequences(X)[0]

    def _decisive(self, lengths: I64, samples: int) -> Bools:
        """(sequences, samples): the steps before each end and past the washout (all of a
        sequence's steps when it is not longer than the washout)."""
        steps = np.arange(samples)[None, :]
        short = lengths[:, None] <= self.washout
        out: Bools = (steps < lengths[:, None]) & ((steps >= self.washout) | short)
        return out

    def _inputs(self) -> InputMap:
        return InputMap(self.input_mean_, self.input_scale_, self.input_components_)

    def _state_batches(self, u: F64, lengths: I64) -> Iterator[tuple[I64, int, F64]]:
        """(positions, steps, states (batch, steps, features)) over batches of sequences of
        similar length that fit in memory; each batch runs up to its longest member's end."""
        inputs = self._inputs()
        width = max(self._state_width(inputs.dims), 1)
        for rows in length_batches(lengths, 8 * width * 3, _BATCH_BYTES):
            steps = int(lengths[rows].max())
            yield rows, steps, self._expand(inputs.apply(u[rows, :steps]))

    def _state_width(self, dims: int) -> int:
        return dims

    def _methods(self) -> frozenset[str]:
        return frozenset({"decision_function"})

    # --- predicting ---------------------------------------------------------------------
    def _segment_scores(self, scores: F64, lengths: I64) -> F64:
        """A segment's score per class: the mean over its steps past the washout."""
        keep = self._decisive(lengths, scores.shape[1])
        total = np.where(keep[:, :, None], scores, 0.0).sum(axis=1)
        out: F64 = total / keep.sum(axis=1)[:, None]
        return out

    def step_scores(self, X: object) -> F64:
        """The readout of every step and class, (segments, samples, classes); the steps past
        a sequence's end hold its segment's mean score."""
        scores, lengths = self._raw_scores(X)
        pad = ~real_steps(lengths, scores.shape[1])
        if pad.any():
            means = self._segment_scores(scores, lengths)
            scores[pad] = np.broadcast_to(means[:, None, :], scores.shape)[pad]
        return scores

    def predict_steps(self, X: object) -> npt.NDArray[Any]:
        """The class of every step, (segments, samples); past a sequence's end, its class."""
        out: npt.NDArray[Any] = self.classes_[np.argmax(self.step_scores(X), axis=2)]
        return out

    def predict(self, X: object) -> npt.NDArray[Any]:
        """The class of each segment: the argmax of its steps' mean score."""
        scores = self._segment_scores(*self._raw_scores(X))
        out: npt.NDArray[Any] = self.classes_[np.argmax(scores, axis=1)]
        return out

    def predict_confidence(self, X: object) -> tuple[npt.NDArray[Any], F64]:
        probs = self._segment_probabilities(self._segment_scores(*self._raw_scores(X)))
        codes = np.argmax(probs, axis=1)
        out: npt.NDArray[Any] = self.classes_[codes]
        return out, probs[np.arange(len(codes)), codes]

    def _segment_probabilities(self, scores: F64) -> F64:
        return softmax_scores(scores, len(self.classes_))


def _step_targets(
    labels: npt.NDArray[Any], shape: tuple[int, ...], step_labels: object, step_valid: object
) -> tuple[npt.NDArray[Any], Bools]:
    """(labels per step, which steps have one), (segments, samples) each."""
    n, _channels, samples = shape
    if step_labels is None:
        return np.repeat(labels[:, None], samples, axis=1), np.ones((n, samples), dtype=bool)
    steps = np.asarray(step_labels)
    if steps.shape != (n, samples):
        raise ValueError(
            f"step_labels must be (segments, samples) = {(n, samples)}, got {steps.shape}"
        )
    valid = (
        np.ones((n, samples), dtype=bool)
        if step_valid is None
        else np.asarray(step_valid, dtype=bool)
    )
    if valid.shape != (n, samples):
        raise ValueError(f"step_valid must be (segments, samples) = {(n, samples)}")
    if not valid.any():
        raise ValueError("no step has a label (step_valid is false everywhere)")
    return steps, valid


@dataclass(eq=False, repr=False, kw_only=True)
class _SupervisedStepClassifier(StepClassifier):
    """A ridge readout of the states on +1/-1 targets per terrain."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "ridge": Param(float, _RIDGE, non_negative)
    }

    ridge: float = 1e-6

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        return {**super().tunable(), "ridge": (1e-8, 1.0, True)}

    def _check_params(self) -> None:
        super()._check_params()
        if not self.ridge >= 0:
            raise ValueError(f"ridge must not be negative, got {self.ridge!r}")

    def _fit_readout(self, u: F64, lengths: I64, codes: npt.NDArray[np.int64], mask: Bools) -> None:
        k = len(self.classes_)
        gram: F64 | None = None
        cross: F64 | None = None
        count = 0
        for rows, steps, states in self._state_batches(u, lengths):
            chosen = mask[rows, :steps]
            picked = states[chosen]
            design = np.hstack([picked, np.ones((len(picked), 1))])
            targets = -np.ones((len(picked), k))
            targets[np.arange(len(picked)), codes[rows, :steps][chosen]] = 1.0
            gram = design.T @ design if gram is None else gram + design.T @ design
            cross = design.T @ targets if cross is None else cross + design.T @ targets
            count += len(picked)
        assert gram is not None and cross is not None
        penalty = self.ridge * np.eye(len(gram))
        penalty[-1, -1] = 0.0  # the bias is not penalised
        self.readout_ = np.linalg.lstsq(gram / count + penalty, cross / count, rcond=None)[0]

    def _raw_scores(self, X: object) -> tuple[F64, I64]:
        segments, lengths = self._checked_sequences(X)
        u = segments.transpose(0, 2, 1)
        out = np.full((u.shape[0], u.shape[1], len(self.classes_)), np.nan)
        for rows, steps, states in self._state_batches(u, lengths):
            out[rows, :steps] = states @ self.readout_[:-1] + self.readout_[-1]
        out[~real_steps(lengths, u.shape[1])] = np.nan
        return out, lengths

    def decision_function(self, X: object) -> F64:
        """Each segment's mean readout per class (past the washout); for two classes, the
        second's minus the first's (positive: the second class)."""
        scores = self._segment_scores(*self._raw_scores(X))
        if scores.shape[1] == 2:
            binary: F64 = scores[:, 1] - scores[:, 0]
            return binary
        return scores


class PuppyLRClassifier(_SupervisedStepClassifier):
    """puppy-lr: the exponential low-pass of the inputs with a linear-regression readout."""

    def _expand(self, u: F64) -> F64:
        return leaky(u, self.leak_rate)


@dataclass(eq=False, repr=False, kw_only=True)
class PuppyELMClassifier(_SupervisedStepClassifier):
    """puppy-elm: a leaky ELM (fixed input weights in {-1, 0, 1}, tanh) and a ridge readout."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_nodes": Param(int, _NODES, positive),
        "input_scaling": Param(float, _SCALING, positive),
    }

    n_nodes: int = 100
    input_scaling: float = 0.5

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        return {
            **super().tunable(),
            "input_scaling": (0.01, 5.0, True),
            "n_nodes": (20.0, 300.0, True),
        }

    def _check_params(self) -> None:
        super()._check_params()
        if self.n_nodes < 1 or not self.input_scaling > 0:
            raise ValueError("n_nodes must be at least 1 and input_scaling positive")

    def _init_weights(self, rng: np.random.RandomState, dims: int) -> None:
        self.w_in_ = self.input_scaling * random_input_weights(rng, self.n_nodes, dims + 1)

    def _state_width(self, dims: int) -> int:
        return self.n_nodes

    def _expand(self, u: F64) -> F64:
        return elm_states(u, self.w_in_, self.leak_rate)


@dataclass(eq=False, repr=False, kw_only=True)
class PuppyRCClassifier(PuppyELMClassifier):
    """puppy-rc: a leaky ESN (standard normal reservoir scaled to a spectral radius) and a
    ridge readout."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "spectral_radius": Param(float, _RADIUS, non_negative)
    }

    spectral_radius: float = 0.9

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        return {**super().tunable(), "spectral_radius": (0.1, 1.5, False)}

    def _check_params(self) -> None:
        super()._check_params()
        if not self.spectral_radius >= 0:
            raise ValueError(f"spectral_radius must not be negative, got {self.spectral_radius}")

    def _init_weights(self, rng: np.random.RandomState, dims: int) -> None:
        super()._init_weights(rng, dims)
        self.w_res_ = random_reservoir(rng, self.n_nodes, self.spectral_radius)

    def _expand(self, u: F64) -> F64:
        return reservoir_states(u, self.w_in_, self.w_res_, self.leak_rate)


@dataclass(eq=False, repr=False, kw_only=True)
class _SlowStepClassifier(StepClassifier):
    """SFA then FastICA terrain cells, read out by per-cell histograms and Bayes' rule."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_slow": Param(int, _SLOW, positive),
        "n_bins": Param(int, _BINS, at_least(2)),
    }

    n_slow: int = 8
    n_bins: int = 10

    def _check_params(self) -> None:
        super()._check_params()
        if self.n_slow < 1 or self.n_bins < 2:
            raise ValueError("n_slow must be at least 1 and n_bins at least 2")

    def _methods(self) -> frozenset[str]:
        return frozenset({"predict_proba"})

    def _check_width(self, dims: int, rows: int) -> None:
        """A clear error where the states are too wide for slow feature analysis."""
        width = self._state_width(dims)
        if width <= MAX_SLOW_WIDTH:
            return
        fits = max(d for d in range(1, dims + 1) if self._state_width(d) <= MAX_SLOW_WIDTH)
        raise ModelInputError(
            f"{type(self).__name__}: {dims} input rows (of {rows}, pca_rate={self.pca_rate:g}) "
            f"make states {width:,} wide, more than the {MAX_SLOW_WIDTH:,} slow feature "
            f"analysis takes (its moments would need {2 * 8 * width**2 / 2**30:.1f} GiB); keep "
            f"at most {fits} rows: pca_rate={np.floor(100 * fits / rows) / 100:g} or fewer channels"
        )

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        return {"leak_rate": (0.01, 1.0, True), "pca_rate": (0.2, 1.0, False)}

    def _fit_readout(self, u: F64, lengths: I64, codes: npt.NDArray[np.int64], mask: Bools) -> None:
        self._check_width(self._inputs().dims, u.shape[2])
        moments: Moments | None = None
        for rows, steps, states in self._state_batches(u, lengths):
            moments = moments or Moments(states.shape[2])
            moments.add(states, mask[rows, :steps])
        assert moments is not None
        self.slow_mean_, self.slow_projection_ = slow_projection(moments, self.n_slow)
        slow_sample = self._sample(u, lengths, mask)
        seed = int(check_random_state(self.random_state).randint(2**31 - 1))
        self.ica_mean_, self.ica_unmixing_ = fit_cells(slow_sample, seed)
        cells = self._cells_of_slow(slow_sample)
        edges = CellHistograms.edges_from(cells, self.n_bins)
        counts = np.zeros((cells.shape[1], len(self.classes_), self.n_bins))
        for rows, steps, states in self._state_batches(u, lengths):
            chosen = mask[rows, :steps]
            bins = CellHistograms.bins_of(self._cells_of_states(states[chosen]), edges)
            labels = codes[rows, :steps][chosen]
            for i in range(bins.shape[1]):
                np.add.at(counts[i], (labels, bins[:, i]), 1.0)
        readout = CellHistograms.from_counts(edges, counts)
        self.bin_edges_, self.log_likelihood_ = readout.edges, readout.log_likelihood
        self.log_prior_ = readout.log_prior

    def _sample(self, u: F64, lengths: I64, mask: Bools) -> F64:
        """Slow features of an evenly spaced sample of at most _ICA_STEPS training steps."""
        total = int(mask.sum())
        stride = max(1, total // _ICA_STEPS)
        parts, seen = [], 0
        for rows, steps, states in self._state_batches(u, lengths):
            picked = states[mask[rows, :steps]]
            offset = (-seen) % stride
            parts.append(picked[offset::stride])
            seen += len(picked)
        slow: F64 = (np.concatenate(parts) - self.slow_mean_) @ self.slow_projection_
        return slow

    def _cells_of_slow(self, slow: F64) -> F64:
        out: F64 = (slow - self.ica_mean_) @ self.ica_unmixing_.T
        return out

    def _cells_of_states(self, states: F64) -> F64:
        return self._cells_of_slow((states - self.slow_mean_) @ self.slow_projection_)

    def _raw_scores(self, X: object) -> tuple[F64, I64]:
        """P(terrain | terrain cells) of every step, (segments, samples, classes), NaN past
        a sequence's end; the sequences' lengths."""
        segments, lengths = self._checked_sequences(X)
        u = segments.transpose(0, 2, 1)
        readout = CellHistograms(self.bin_edges_, self.log_likelihood_, self.log_prior_)
        out = np.full((u.shape[0], u.shape[1], len(self.classes_)), np.nan)
        for rows, steps, states in self._state_batches(u, lengths):
            bins = CellHistograms.bins_of(self._cells_of_states(states), self.bin_edges_)
            log_post = readout.log_posterior(bins)
            log_post -= log_post.max(axis=-1, keepdims=True)
            probs = np.exp(log_post)
            out[rows, :steps] = probs / probs.sum(axis=-1, keepdims=True)
        out[~real_steps(lengths, u.shape[1])] = np.nan
        return out, lengths

    def _segment_probabilities(self, scores: F64) -> F64:
        return scores  # the mean of the steps' posteriors sums to one already

    def predict_proba(self, X: object) -> F64:
        """Each segment's mean posterior per class over its steps past the washout."""
        return self._segment_scores(*self._raw_scores(X))


@dataclass(eq=False, repr=False, kw_only=True)
class PuppyRCSFAClassifier(_SlowStepClassifier):
    """puppy-rc-sfa: a leaky ESN, slow feature analysis and FastICA terrain cells, read out
    by histograms and Bayes' rule."""

    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_nodes": Param(int, _NODES, positive),
        "spectral_radius": Param(float, _RADIUS, non_negative),
        "input_scaling": Param(float, _SCALING, positive),
    }

    n_nodes: int = 100
    spectral_radius: float = 0.9
    input_scaling: float = 0.5

    def tunable(self) -> dict[str, tuple[float, float, bool]]:
        return {
            **super().tunable(),
            "input_scaling": (0.01, 5.0, True),
            "n_nodes": (20.0, 300.0, True),
            "spectral_radius": (0.1, 1.5, False),
        }

    def _check_params(self) -> None:
        super()._check_params()
        if self.n_nodes < 1 or not self.input_scaling > 0 or not self.spectral_radius >= 0:
            raise ValueError("n_nodes >= 1, input_scaling > 0 and spectral_radius >= 0")

    def _init_weights(self, rng: np.random.RandomState, dims: int) -> None:
        self.w_in_ = self.input_scaling * random_input_weights(rng, self.n_nodes, dims + 1)
        self.w_res_ = random_reservoir(rng, self.n_nodes, self.spectral_radius)

    def _state_width(self, dims: int) -> int:
        return self.n_nodes

    def _expand(self, u: F64) -> F64:
        return reservoir_states(u, self.w_in_, self.w_res_, self.leak_rate)


class PuppySFA2Classifier(_SlowStepClassifier):
    """puppy-sfa2: the low-passed inputs expanded quadratically, slow feature analysis and
    FastICA terrain cells, read out by histograms and Bayes' rule (the seed's baseline)."""

    def _state_width(self, dims: int) -> int:
        return dims + dims * (dims - 1) // 2

    def _expand(self, u: F64) -> F64:
        return quadratic(leaky(u, self.leak_rate))
