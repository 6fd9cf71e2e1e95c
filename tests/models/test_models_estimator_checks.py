"""scikit-learn's estimator checks on every registered pipeline and the 2D classifiers.

The checks make 2D data (samples, features), and the pipelines take X as (segments,
channels, samples). They accept the flattened form too: with one name in `channel_names`,
a check's n features are one signal of n samples. So the checks run on the whole pipelines,
validation, label encoding, cloning, fit/predict contracts, pickling (through the torch-free
state of the aeon ones), invariance to sample order and subsets, NaN and inf refused,
feature-count checks after fit, classes_ and decision_function/predict_proba shapes.

What does not apply:
- sherpatt-svm, `check_classifiers_train`: its features are moments over time, and a blob
  of 2 features read as a 2-sample signal keeps only its mean and spread, which do not
  separate the blobs linearly; `ForwardSelectionSVC` (the classifier behind the features)
  passes that check on the blobs themselves.
- The aeon pipelines pad checks' short signals to their kernel length (9 or 10 samples), so
  every check runs; multirocket-hydra's take about 30 s (50k MultiRocket features per fit)
  and are marked slow.
"""

from __future__ import annotations

import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from terrainlog.models import (
    PUKSVC,
    AlofClassifier,
    ForwardSelectionSVC,
    MiniRocketPipeline,
    MultiRocketHydraPipeline,
    QuantPipeline,
    RocketFusionClassifier,
    SailRClassifier,
    SherpaTTClassifier,
)

MOMENTS_NOT_BLOBS = (
    "moments over time of a 2-sample signal do not separate 2D blobs linearly; "
    "ForwardSelectionSVC passes this check on the features directly"
)


def _expected_failures(estimator: object) -> dict[str, str]:
    if isinstance(estimator, SherpaTTClassifier):
        return {"check_classifiers_train": MOMENTS_NOT_BLOBS}
    return {}


@parametrize_with_checks(
    [
        SherpaTTClassifier(channel_names=("wrench/w.force.x",)),
        AlofClassifier(channel_names=("wrench/w.force.z",), n_estimators=50),
        SailRClassifier(channel_names=("taxels/f.normal_0",)),
        MiniRocketPipeline(channel_names=("imu/linear_acceleration.z",), n_kernels=84),
        QuantPipeline(channel_names=("imu/linear_acceleration.z",), n_estimators=20),
        RocketFusionClassifier(channel_names=("imu/linear_acceleration.z",), n_kernels=84),
        ForwardSelectionSVC(),
        PUKSVC(),
    ],
    expected_failed_checks=_expected_failures,
)
def test_sklearn_checks(estimator, check) -> None:  # type: ignore[no-untyped-def]
    check(estimator)


@pytest.mark.slow
@parametrize_with_checks(
    [MultiRocketHydraPipeline(channel_names=("imu/linear_acceleration.z",), n_groups=8)]
)
def test_sklearn_checks_hydra(estimator, check) -> None:  # type: ignore[no-untyped-def]
    check(estimator)
