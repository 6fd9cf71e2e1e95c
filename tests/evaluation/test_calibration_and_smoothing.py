"""Calibration, ECE, reliability, the HMM smoother and switch delays, on arrays with known
answers (exact enumeration of an HMM's paths, hand-computed ECE)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from terrainlog.evaluation import expected_calibration_error, reliability, switch_delays
from terrainlog.models.calibration import Calibrator, softmax_rows
from terrainlog.models.smoothing import HMMSmoother, chains


def test_ece_by_hand() -> None:
    # bin 0.6-0.7: two at 0.65, one right (|0.5 - 0.65| = 0.15); bin 0.9-1.0: 0.95 and 1.0,
    # both right (|1 - 0.975| = 0.025); weights 2/4 each
    confidence = [0.65, 0.65, 0.95, 1.0]
    correct = [1, 0, 1, 1]
    assert expected_calibration_error(confidence, correct) == pytest.approx(
        0.5 * 0.15 + 0.5 * 0.025
    )
    table = reliability(confidence, correct)
    assert [b.count for b in table] == [0, 0, 0, 0, 0, 0, 2, 0, 0, 2]  # 1.0 in the last bin
    assert table[9].confidence == pytest.approx(0.975)
    assert np.isnan(table[0].accuracy)
    assert expected_calibration_error([], []) == 0.0
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        expected_calibration_error([1.5], [1])


def _tiny_spread(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two-class log scores whose softmax gives every segment 0.7112344..0.7112349 (a ridge
    readout's decision d = d0 + 6e-7 u), right more often the larger u."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1, 1, n)
    d = 0.5 * np.log(0.71123465 / (1 - 0.71123465)) + 6e-7 * u
    z = np.log(softmax_rows(np.stack([-d, d], axis=1)))
    right = rng.uniform(size=n) < 1 / (1 + np.exp(-4 * u))
    y = np.where(right, 1, 0)  # class 1 is always the prediction
    return z, y


@pytest.mark.parametrize("method", ["temperature", "isotonic"])
def test_calibration_spreads_a_tiny_spread(method: str) -> None:
    z_fit, y_fit = _tiny_spread(3000, 1)
    z, y = _tiny_spread(3000, 2)
    raw = softmax_rows(z)[:, 1]
    assert raw.min() >= 0.7112344 and raw.max() <= 0.7112349
    calibrator = Calibrator(method).fit(z_fit, y_fit)
    calibrated = calibrator.confidence(z, np.ones(len(y), dtype=np.int64))
    right = y == 1
    assert expected_calibration_error(raw, right) > 0.15
    assert expected_calibration_error(calibrated, right) < 0.05
    assert calibrated.max() - calibrated.min() > 0.5
    # the order is the scores' order (ties allowed for isotonic's steps)
    order = np.argsort(raw)
    assert np.all(np.diff(calibrated[order]) >= -1e-12)


def test_temperature_cools_overconfident_scores() -> None:
    rng = np.random.default_rng(0)
    n, k = 4000, 4
    y = rng.integers(0, k, n)
    logits = rng.normal(0, 1, (n, k))
    logits[np.arange(n), y] += 1.0  # right about half the time
    z = np.log(softmax_rows(5.0 * logits))  # but scored as if sure
    fit, test = slice(0, 2000), slice(2000, None)
    calibrator = Calibrator("temperature").fit(z[fit], y[fit])
    predicted = z[test].argmax(axis=1)
    right = predicted == y[test]
    raw = softmax_rows(z[test]).max(axis=1)
    calibrated = calibrator.confidence(z[test], predicted)
    assert expected_calibration_error(raw, right) > 0.2
    assert expected_calibration_error(calibrated, right) < 0.04
    assert calibrator.params["temperature"] > 2
    # the class bias may move near ties (its estimate is noisy), no more
    agree = calibrator.probabilities(z[test]).argmax(axis=1) == predicted
    assert agree.mean() > 0.9
    again = Calibrator.from_json(calibrator.as_json())
    assert np.array_equal(again.probabilities(z[test]), calibrator.probabilities(z[test]))


def test_a_class_the_model_never_saw_stays_at_zero() -> None:
    with np.errstate(divide="ignore"):
        z = np.log(np.array([[0.7, 0.3, 0.0], [0.2, 0.8, 0.0], [0.6, 0.4, 0.0]] * 20))
    y = np.array([0, 1, 1] * 20)
    for method in ("temperature", "isotonic"):
        p = Calibrator(method).fit(z, y).probabilities(z)
        assert np.allclose(p.sum(axis=1), 1.0)
        assert np.all(p[:, 2] == 0.0)
    with pytest.raises(ValueError, match="no segment"):
        Calibrator().fit(z, np.full(len(z), 2))  # every true class unseen
    with pytest.raises(ValueError, match="calibration method"):
        Calibrator("platt")


def _exact_marginals(hmm: HMMSmoother, proba: np.ndarray, upto: int | None) -> np.ndarray:
    """p(class_t | observations 1..upto(t)) by enumerating every path."""
    length, k = proba.shape
    emission = proba / hmm.prior_
    out = np.zeros((length, k))
    for t in range(length):
        last = length if upto is None else t + 1
        for path in itertools.product(range(k), repeat=last):
            weight = hmm.prior_[path[0]] * emission[0, path[0]]
            for s in range(1, last):
                weight *= hmm.transition_[path[s - 1], path[s]] * emission[s, path[s]]
            out[t, path[t]] += weight
        out[t] /= out[t].sum()
    return out


def test_forward_backward_and_filter_equal_path_enumeration() -> None:
    hmm = HMMSmoother(3, alpha=0.5).fit([[0, 0, 0, 1, 1, 2], [2, 2, 1, 1, 1]])
    assert np.allclose(hmm.transition_.sum(axis=1), 1.0)
    # row 1: counts 0->0:0, 1->1:3, 1->2:1 plus 0.5 each over 3 classes
    assert np.allclose(hmm.transition_[1], np.array([0.5, 3.5, 1.5]) / 5.5)
    proba = np.random.default_rng(3).dirichlet(np.ones(3), size=6)
    assert np.allclose(hmm.smooth(proba), _exact_marginals(hmm, proba, None))
    assert np.allclose(hmm.filter(proba), _exact_marginals(hmm, proba, 1))
    again = HMMSmoother.from_json(hmm.as_json())
    assert np.array_equal(again.smooth(proba), hmm.smooth(proba))


def test_long_runs_with_near_zero_probabilities_stay_finite() -> None:
    hmm = HMMSmoother(2, alpha=1.0).fit([[0] * 500 + [1] * 500])
    proba = np.tile([[1e-200, 1.0], [1.0, 0.0]], (2500, 1))
    for out in (hmm.smooth(proba), hmm.filter(proba)):
        assert np.all(np.isfinite(out))
        assert np.allclose(out.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="finite"):
        hmm.smooth(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="fit"):
        HMMSmoother(2).smooth(proba)


def test_smoothing_corrects_isolated_errors_and_follows_a_change() -> None:
    rng = np.random.default_rng(5)
    true = np.array([0] * 40 + [1] * 40)
    proba = np.where(true[:, None] == np.arange(2), 0.7, 0.3)
    flips = rng.choice(80, 12, replace=False)  # 15 % of windows judged wrongly alone
    proba[flips] = proba[flips][:, ::-1]
    raw = proba.argmax(axis=1)
    hmm = HMMSmoother(2, alpha=1.0).fit([[0] * 40 + [1] * 40] * 5)
    smoothed = hmm.smooth(proba).argmax(axis=1)
    filtered = hmm.filter(proba).argmax(axis=1)
    assert (raw == true).mean() == pytest.approx(68 / 80)
    assert (smoothed == true).mean() > 0.95
    (change,) = switch_delays(true, filtered)
    assert change.position == 40 and change.delay is not None and change.delay <= 3


def test_switch_delays() -> None:
    true = [0, 0, 1, 1, 1, 2, 2, 0]
    predicted = [0, 0, 0, 0, 1, 1, 1, 1]
    changes = switch_delays(true, predicted)
    assert [(c.position, c.before, c.after, c.length, c.delay) for c in changes] == [
        (2, 0, 1, 3, 2),
        (5, 1, 2, 2, None),
        (7, 2, 0, 1, None),
    ]
    assert switch_delays([1, 1], [0, 0]) == []


def test_chains_order_each_log_by_time() -> None:
    out = chains(["b", "a", "b", "a"], [5, 9, 1, 2])
    assert [c.tolist() for c in out] == [[3, 1], [2, 0]]


def test_a_floor_keeps_a_few_confident_mistakes_from_outvoting_a_run() -> None:
    # 30 windows of class 0 judged 0.6 for it, 4 judged 1e-9 for it (confidently wrong)
    proba = np.tile([[0.6, 0.4]], (30, 1))
    proba[[3, 9, 15, 21]] = [1e-9, 1 - 1e-9]
    hmm = HMMSmoother(2, alpha=0.1).fit([[0] * 200, [1] * 200])
    assert (hmm.smooth(proba).argmax(axis=1) == 1).sum() >= 4  # the mistakes stand
    floored = HMMSmoother(2, alpha=0.1, floor=0.5).fit([[0] * 200, [1] * 200])
    assert np.all(floored.smooth(proba).argmax(axis=1) == 0)
    assert HMMSmoother.from_json(floored.as_json()).floor == 0.5
    with pytest.raises(ValueError, match="floor"):
        HMMSmoother(2, floor=1.0)


def test_tempered_emissions_keep_a_run_whole() -> None:
    # a run of class 0: 68 windows at 0.7 for it (log-odds 68 x 0.85 = 57.6 in all) and 6
    # in a row confidently wrong (6 x 6.9 = 41.4)
    proba = np.tile([[0.7, 0.3]], (74, 1))
    proba[20:26] = [0.001, 0.999]
    hmm = HMMSmoother(2, alpha=0.1).fit([[0] * 300, [1] * 300])
    assert np.all(hmm.smooth(proba)[20:26].argmax(axis=1) == 1)  # carved out of the run
    tempered = HMMSmoother(2, alpha=0.1, weight=0.1).fit([[0] * 300, [1] * 300])
    assert np.all(tempered.smooth(proba).argmax(axis=1) == 0)
    assert HMMSmoother.from_json(tempered.as_json()).weight == 0.1
    with pytest.raises(ValueError, match="weight"):
        HMMSmoother(2, weight=0.0)
