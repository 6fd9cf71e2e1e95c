"""ALoF's haptic features on signals whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from terrainlog.features.haptic import HAPTIC_FEATURES, HapticFeatures, haptic_features

RATE = 100.0


def test_dominant_frequency_is_searched_above_five_hz() -> None:
    t = np.arange(200) / RATE
    slow_and_big = 3.0 * np.sin(2 * np.pi * 2.0 * t)
    signal = slow_and_big + 0.5 * np.sin(2 * np.pi * 20.0 * t) + 1.0
    got = haptic_features(signal[None, None, :], RATE, 5.0)[0, 0]
    feats = dict(zip(HAPTIC_FEATURES, got, strict=True))
    assert feats["dom_freq"] == pytest.approx(20.0)
    assert feats["std"] == pytest.approx(signal.std())
    assert feats["max"] == signal.max() and feats["min"] == signal.min()
    assert feats["mean"] == pytest.approx(signal.mean())
    spectrum = np.abs(np.fft.rfft(signal))[1:]
    assert feats["spec_std"] == pytest.approx(spectrum.std())


def test_no_bin_above_the_limit_gives_nan() -> None:
    got = haptic_features(np.ones((2, 1, 4)), 8.0, 5.0)  # bins 0, 2, 4 Hz
    assert np.isnan(got[..., HAPTIC_FEATURES.index("dom_freq")]).all()


def test_transformer_names_and_shape() -> None:
    names = ("wrench/lf.force.z", "joints/knee.current")
    x = np.random.default_rng(0).standard_normal((7, 2, 50))
    tr = HapticFeatures(names, rate_hz=RATE).fit(x)
    out = tr.transform(x)
    assert out.shape == (7, 12)
    assert tr.get_feature_names_out()[:2].tolist() == [
        "wrench/lf.force.z:std",
        "wrench/lf.force.z:max",
    ]
    np.testing.assert_allclose(out, tr.transform(x.reshape(7, -1)))  # the flat form


def test_bad_parameters_and_shapes() -> None:
    x = np.zeros((3, 2, 10))
    with pytest.raises(ValueError, match="rate_hz must be positive"):
        HapticFeatures(("a/x", "b/y"), rate_hz=0).fit(x)
    with pytest.raises(ValueError, match="3 channel rows, but channel_names names 2"):
        HapticFeatures(("a/x", "b/y")).fit(np.zeros((3, 3, 10)))
    with pytest.raises(ValueError, match="channel/field"):
        HapticFeatures(("plain",)).fit(np.zeros((3, 1, 10)))
