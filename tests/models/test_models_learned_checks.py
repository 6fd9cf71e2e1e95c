"""scikit-learn's estimator checks on the torch pipelines (tiny networks, few epochs).

As in test_models_estimator_checks, a check's 2D data (samples, features) is read as one
channel of n samples; sailr-cnn and contrastive-attributes resample it to their 69 samples,
resnet1d pads it to 8 samples, spectral-cnn to 32 and rocket-spectral to 32 per bin pooled.

Slow: about 40 s on a quiet 2-core machine (each check fits small networks), so they stay
out of the default suite; `pytest -m slow tests/models/test_models_learned_checks.py`.
"""

from __future__ import annotations

import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from terrainlog.models.contrastive import ContrastiveAttributesClassifier
from terrainlog.models.hybrid import RocketSpectralClassifier
from terrainlog.models.resnet import ResNetClassifier
from terrainlog.models.sailr_cnn import SailRCNNClassifier
from terrainlog.models.spectral import SpectralCNNClassifier

pytestmark = pytest.mark.slow

TINY = {"max_epochs": 15, "patience": 5, "lr": 1e-2, "device": "cpu"}


@parametrize_with_checks(
    [
        SailRCNNClassifier(channel_names=("taxels/f.normal_0",), width=8, hidden=16, **TINY),
        ResNetClassifier(channel_names=("imu/linear_acceleration.z",), width=4, **TINY),
        SpectralCNNClassifier(
            channel_names=("imu/linear_acceleration.z",), width=4, hidden=8, n_models=1, **TINY
        ),
        RocketSpectralClassifier(
            channel_names=("imu/linear_acceleration.z",), n_kernels=84, width=4, hidden=8, **TINY
        ),
        ContrastiveAttributesClassifier(
            channel_names=("imu/linear_acceleration.z",),
            n_iters=5,
            depth=2,
            hidden=8,
            output_dims=16,
            device="cpu",
        ),
    ]
)
def test_sklearn_checks(estimator, check) -> None:  # type: ignore[no-untyped-def]
    check(estimator)
