"""scikit-learn's estimator checks on the feature transformers.

The checks make 2D data (samples, features); the transformers take it as the flattened form
of X (segments, channels, samples), here with one channel, so that a check's n features are
one signal of n samples. Every check applies and passes: fit/transform contracts, cloning,
parameters untouched by fit, NaN and inf refused, feature-count checks after fit,
get_feature_names_out and set_output, float64 output.
"""

from __future__ import annotations

from sklearn.utils.estimator_checks import parametrize_with_checks

from terrainlog.features import HapticFeatures, SherpaTTFeatures, StepFeatures


@parametrize_with_checks(
    [
        SherpaTTFeatures(("wrench/w.force.x",)),
        HapticFeatures(("wrench/w.force.z",)),
        StepFeatures(("taxels/f.normal_0",)),
    ]
)
def test_sklearn_transformer_checks(estimator, check) -> None:  # type: ignore[no-untyped-def]
    check(estimator)
