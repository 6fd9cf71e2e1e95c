"""Puppy II's per-step pipelines (seed 004): estimator checks, learning, determinism, step
labels, the fading memory of the reservoir, and saving with skops.

The data are SYNTHETIC touch forces of a trotting robot (`puppy_sequences`), each terrain
with its own pulse height, width and noise.

What does not apply of scikit-learn's checks: `check_classifiers_train` reads a check's 2D
blobs as one signal of 2 to 3 samples; a per-step readout sees each sample through the same
low-pass (a fixed mix of the features), so it cannot separate arbitrary blobs (RC-SFA's
reservoir sometimes does, so that check may pass or fail for it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skops.io as sio
from puppy_sequences import CHANNELS, switching_sequences, touch_sequences
from sklearn.utils.estimator_checks import parametrize_with_checks

from terrainlog.models import persist
from terrainlog.models.declare import GENERIC_PARAMS
from terrainlog.models.puppy import (
    TRUSTED_TYPES,
    PuppyELMClassifier,
    PuppyLRClassifier,
    PuppyRCClassifier,
    PuppyRCSFAClassifier,
    PuppySFA2Classifier,
    StepClassifier,
)
from terrainlog.models.puppy.dynamics import leaky, random_reservoir, reservoir_states
from terrainlog.models.puppy.sequences import pad_sequences
from terrainlog.models.puppy_registry import PUPPY_PIPELINES
from terrainlog.models.registry import PIPELINES, ParamError, make_config

ONE = ("taxels/f.normal_0",)
FEW_SAMPLES = (
    "a per-step readout sees a check's 2D blobs as a 2-3 sample signal through one "
    "low-pass, a fixed mix of the features, which does not separate arbitrary blobs"
)


def _all(channel_names: tuple[str, ...], nodes: int = 40) -> list[StepClassifier]:
    return [
        PuppyLRClassifier(channel_names=channel_names),
        PuppyELMClassifier(channel_names=channel_names, n_nodes=nodes),
        PuppyRCClassifier(channel_names=channel_names, n_nodes=nodes),
        PuppyRCSFAClassifier(channel_names=channel_names, n_nodes=nodes),
        PuppySFA2Classifier(channel_names=channel_names),
    ]


@parametrize_with_checks(
    [est.set_params(washout=0) for est in _all(ONE, nodes=20)],
    expected_failed_checks=lambda _est: {"check_classifiers_train": FEW_SAMPLES},
)
def test_sklearn_estimator_checks(estimator: object, check: object) -> None:
    check(estimator)  # type: ignore[operator]


@pytest.mark.parametrize("estimator", _all(CHANNELS), ids=lambda e: type(e).__name__)
def test_every_pipeline_learns_terrain_per_step_above_chance(estimator: StepClassifier) -> None:
    X, y, _runs = touch_sequences(48, seed=0)
    X_test, y_test, _ = touch_sequences(24, seed=7)
    estimator.fit(X, y)
    steps = estimator.predict_steps(X_test)
    assert steps.shape == (24, X_test.shape[2])
    step_accuracy = float(np.mean(steps == y_test[:, None]))
    chance = 1 / 3
    # LR is linear in low-passed forces, whose mean barely differs between terrains; SFA2
    # is the seed's weak baseline
    weak = {PuppyLRClassifier: 0.05, PuppySFA2Classifier: 0.2}
    floor = chance + weak.get(type(estimator), 0.3)
    assert step_accuracy > floor, step_accuracy
    assert np.mean(estimator.predict(X_test) == y_test) > chance + 0.1
    labels, confidence = estimator.predict_confidence(X_test)
    assert np.array_equal(labels, estimator.predict(X_test))
    assert np.all((confidence > 0) & (confidence <= 1))


@pytest.mark.parametrize("estimator", _all(CHANNELS), ids=lambda e: type(e).__name__)
def test_the_same_seed_gives_the_same_model(estimator: StepClassifier) -> None:
    X, y, _runs = touch_sequences(30, seed=1)
    first = estimator.fit(X, y).step_scores(X)
    again = type(estimator)(**estimator.get_params()).fit(X, y).step_scores(X)
    assert np.array_equal(first, again)
    if not isinstance(estimator, PuppyLRClassifier | PuppySFA2Classifier):
        other = type(estimator)(**{**estimator.get_params(), "random_state": 5}).fit(X, y)
        assert not np.array_equal(first, other.step_scores(X))  # other random weights


def test_step_labels_train_each_step_on_its_own_terrain() -> None:
    X, y, steps = switching_sequences(48, seed=0)
    X_test, _y, steps_test = switching_sequences(24, seed=3)
    with_steps = PuppyRCClassifier(channel_names=CHANNELS, n_nodes=60)
    with_steps.fit(X, y, step_labels=steps)
    segment_only = PuppyRCClassifier(channel_names=CHANNELS, n_nodes=60).fit(X, y)
    right = float(np.mean(with_steps.predict_steps(X_test) == steps_test))
    assert right > 0.75
    assert right > float(np.mean(segment_only.predict_steps(X_test) == steps_test)) + 0.2


def test_unlabelled_steps_are_not_trained_on() -> None:
    X, y, steps = switching_sequences(30, seed=0)
    valid = np.ones(steps.shape, dtype=bool)
    valid[:, 90:110] = False  # the switch itself left unlabelled
    poisoned = steps.copy()
    poisoned[~valid] = 2  # whatever stands there must not matter
    a = PuppyLRClassifier(channel_names=CHANNELS).fit(X, y, step_labels=steps, step_valid=valid)
    b = PuppyLRClassifier(channel_names=CHANNELS)
    b.fit(X, y, step_labels=poisoned, step_valid=valid)
    assert np.array_equal(a.step_scores(X), b.step_scores(X))
    with pytest.raises(ValueError, match="no step has a label"):
        PuppyLRClassifier(channel_names=CHANNELS).fit(
            X, y, step_labels=steps, step_valid=np.zeros(steps.shape, dtype=bool)
        )
    with pytest.raises(ValueError, match="step_labels must be"):
        PuppyLRClassifier(channel_names=CHANNELS).fit(X, y, step_labels=steps[:, :10])


def test_the_reservoir_remembers_what_the_elm_forgets() -> None:
    """Two classes whose inputs hold the same pulses in another order: telling them apart at
    the end needs memory of the order (the seed's point about recurrent connections)."""
    rng = np.random.default_rng(0)
    n, samples = 80, 60
    X = np.zeros((n, 1, samples))
    y = np.arange(n) % 2
    for i in range(n):
        first, second = (10, 25) if y[i] == 0 else (25, 10)
        X[i, 0, first : first + 5] = 1.0
        X[i, 0, second + 15 : second + 20] = -1.0
        X[i, 0] += 0.05 * rng.standard_normal(samples)
    late = np.zeros((n, samples), dtype=bool)
    late[:, 50:] = True
    steps = np.repeat(y[:, None], samples, axis=1)
    scores = {}
    for est in (
        PuppyELMClassifier(channel_names=ONE, n_nodes=50, leak_rate=0.5, washout=0),
        PuppyRCClassifier(channel_names=ONE, n_nodes=50, leak_rate=0.5, washout=0),
    ):
        est.fit(X[:40], y[:40], step_labels=steps[:40], step_valid=late[:40])
        scores[type(est).__name__] = float(
            np.mean(est.predict_steps(X[40:])[:, 50:] == y[40:, None])
        )
    assert scores["PuppyRCClassifier"] > scores["PuppyELMClassifier"] + 0.15, scores


def _unequal_runs(n: int, seed: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Runs of 60 to 400 samples of the synthetic touch forces, and their terrains."""
    X, y, _runs = touch_sequences(n, samples=400, seed=seed)
    lengths = np.random.default_rng(seed).integers(60, 401, size=n)
    return [X[i, :, : lengths[i]] for i in range(n)], y


@pytest.mark.parametrize("estimator", _all(CHANNELS, nodes=30), ids=lambda e: type(e).__name__)
def test_runs_of_unequal_length_leave_no_trace_of_their_padding(
    estimator: StepClassifier,
) -> None:
    runs, y = _unequal_runs(24, seed=4)
    X = pad_sequences(runs)
    assert X.shape[2] == max(r.shape[1] for r in runs)
    wider = np.concatenate([X, np.full((len(runs), X.shape[1], 150), np.nan)], axis=2)
    model = estimator.fit(X, y)
    scores = model.step_scores(X)
    again = type(estimator)(**estimator.get_params()).fit(wider, y)
    assert np.array_equal(again.step_scores(X), scores)  # more padding: the same model
    segments = model.predict(X)
    steps = model.predict_steps(X)
    # a histogram bin edge may fall between two roundings of the same state
    share = 0.99 if isinstance(model, PuppyRCSFAClassifier | PuppySFA2Classifier) else 1.0
    for k, run in enumerate(runs):  # alone, without padding: what it got in the batch
        n = run.shape[1]
        close = np.isclose(model.step_scores(run[None])[0], scores[k, :n]).all(axis=1)
        assert close.mean() >= share, (k, close.mean())
        assert model.predict(run[None])[0] == segments[k]
        assert (steps[k, n:] == segments[k]).all()  # past its end: the run's class
    test_runs, test_y = _unequal_runs(18, seed=9)
    right = float(np.mean(model.predict(pad_sequences(test_runs)) == test_y))
    assert right > 1 / 3 + 0.1, right


def test_nan_inside_a_sequence_is_refused() -> None:
    runs, y = _unequal_runs(12, seed=1)
    X = pad_sequences(runs)
    inside = X.copy()
    inside[2, :, 10] = np.nan
    one_row = X.copy()
    n = runs[3].shape[1]
    one_row[3, 0, n - 5 : n] = np.nan  # a tail on one row only is not an end
    model = PuppyLRClassifier(channel_names=CHANNELS)
    for bad, segment in ((inside, 2), (one_row, 3)):
        with pytest.raises(ValueError, match=f"NaN inside segment {segment}"):
            model.fit(bad, y)
    model.fit(X, y)
    with pytest.raises(ValueError, match="NaN inside segment 2"):
        model.predict(inside)


def test_dynamics_follow_the_seed_equations() -> None:
    u = np.random.default_rng(0).standard_normal((2, 5, 3))
    x = leaky(u, 0.3)
    assert np.allclose(x[:, 0], 0.3 * u[:, 0])
    assert np.allclose(x[:, 3], 0.7 * x[:, 2] + 0.3 * u[:, 3])
    rng = np.random.RandomState(0)
    w_res = random_reservoir(rng, 30, 0.9)
    assert np.isclose(np.max(np.abs(np.linalg.eigvals(w_res))), 0.9)
    w_in = np.random.RandomState(1).randint(-1, 2, size=(30, 4)).astype(float)
    states = reservoir_states(u, w_in, w_res, 0.3)
    manual = 0.7 * states[:, 1] + 0.3 * np.tanh(
        states[:, 1] @ w_res.T + u[:, 2] @ w_in[:, :3].T + w_in[:, 3]
    )
    assert np.allclose(states[:, 2], manual)


@pytest.mark.parametrize("estimator", _all(CHANNELS, nodes=20), ids=lambda e: type(e).__name__)
def test_a_skops_round_trip_predicts_the_same(estimator: StepClassifier, tmp_path: Path) -> None:
    X, y, _runs = touch_sequences(24, samples=80, seed=2)
    estimator.fit(X, y)
    data = sio.dumps(estimator)
    untrusted = set(sio.get_untrusted_types(data=data)) - set(persist.TRUSTED_TYPES)
    assert untrusted <= set(TRUSTED_TYPES)  # nothing but the puppy classes needs trusting
    loaded = sio.loads(data, trusted=[*persist.TRUSTED_TYPES, *TRUSTED_TYPES])
    assert np.array_equal(loaded.step_scores(X), estimator.step_scores(X))


@pytest.mark.skipif(
    not set(TRUSTED_TYPES) <= set(persist.TRUSTED_TYPES),
    reason="persist.TRUSTED_TYPES does not list terrainlog.models.puppy.TRUSTED_TYPES yet",
)
def test_save_model_and_load_model_keep_a_puppy_pipeline(tmp_path: Path) -> None:
    X, y, _runs = touch_sequences(24, samples=80, seed=2)
    model = PuppyRCClassifier(channel_names=CHANNELS, n_nodes=20).fit(X, y)
    sha = persist.save_model(model, tmp_path / "model.skops")
    loaded = persist.load_model(tmp_path / "model.skops", sha)
    assert np.array_equal(loaded.predict_steps(X), model.predict_steps(X))


def test_registrations_build_the_classifiers_and_check_parameters() -> None:
    assert set(PUPPY_PIPELINES) == {
        "puppy-lr",
        "puppy-elm",
        "puppy-rc",
        "puppy-rc-sfa",
        "puppy-sfa2",
    }
    for name, spec in PUPPY_PIPELINES.items():
        assert PIPELINES[name] is spec  # registered into the one registry
        model = spec.build(CHANNELS, {})
        assert isinstance(model, StepClassifier), name
        assert model.get_tags()["per_step"]
        generic = set(GENERIC_PARAMS)  # every pipeline's, not the estimator's
        assert set(model.get_params()) - {"channel_names"} == set(make_config(name)) - generic
    bad = [("leak_rate", 0.0), ("pca_rate", 1.5), ("washout", -1), ("inner_folds", 1)]
    for key, value in bad:
        with pytest.raises(ParamError, match=f"puppy-rc: {key} must be"):
            make_config("puppy-rc", {key: value})
        with pytest.raises(ValueError, match=key):  # fit checks them too
            PuppyRCClassifier(CHANNELS, **{key: value}).fit(*touch_sequences(8, seed=0)[:2])
    with pytest.raises(ParamError):
        make_config("sherpatt-svm", {"leak_rate": "0.1"})  # not a parameter of other pipelines


def test_states_too_wide_for_slow_features_are_a_clear_error_naming_what_fits(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from terrainlog.models.puppy import classifiers

    monkeypatch.setattr(classifiers, "MAX_SLOW_WIDTH", 200)  # 4,096 in use; small and quick here
    rng = np.random.default_rng(0)
    X = rng.normal(size=(8, 30, 40))  # 30 rows: SFA2's expansion is 465 wide
    y = np.array(["ice", "snow"] * 4)
    names = [f"imu/r{i}" for i in range(30)]
    with pytest.raises(
        ValueError, match=r"30 input rows .* 465 wide.* at most 19 rows: pca_rate=0.63 "
    ):
        PuppySFA2Classifier(channel_names=names).fit(X, y)
    model = PuppySFA2Classifier(channel_names=names, pca_rate=0.63).fit(X, y)  # what it says
    assert model.input_components_.shape[0] == 19
    assert set(model.predict(X)) <= {"ice", "snow"}
