"""ALoF's haptic features (seed 003, section II.E.3), for any set of channels.

For every row of X (the seed used three foot forces and the knee motor current):

| feature | meaning |
|---|---|
| std | standard deviation in the time domain (1/N) |
| max, min | largest and smallest sample |
| mean | mean in the time domain |
| dom_freq | frequency (Hz) of the spectrum's peak above `min_frequency_hz` (5 Hz in the seed) |
| spec_std | standard deviation of the magnitude spectrum (one-sided, without the 0 Hz bin) |

The seed counts five features per signal, max and min being one item: 4 signals give its
20 features, which are 24 numbers. A segment too short, or sampled too slowly, to have a
bin above `min_frequency_hz` gets NaN for dom_freq.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, TransformerMixin  # type: ignore[import-untyped,unused-ignore]
from sklearn.utils.validation import check_is_fitted  # type: ignore[import-untyped,unused-ignore]

from terrainlog.features.channels import check_channel_names
from terrainlog.features.segments import F64, as_segments, check_n_features

__all__ = ["HAPTIC_FEATURES", "HapticFeatures", "haptic_features"]

HAPTIC_FEATURES = ("std", "max", "min", "mean", "dom_freq", "spec_std")


def haptic_features(segments: F64, rate_hz: float, min_frequency_hz: float) -> F64:
    """(segments, channels, samples) -> (segments, channels, 6) in HAPTIC_FEATURES order."""
    n = segments.shape[-1]
    spectrum = np.abs(np.fft.rfft(segments, axis=-1))
    freqs = np.fft.rfftfreq(n, d=1.0 / rate_hz)
    above = freqs > min_frequency_hz
    if above.any():
        peak = np.argmax(np.where(above, spectrum, -np.inf), axis=-1)
        dominant = freqs[peak]
    else:
        dominant = np.full(segments.shape[:-1], np.nan)
    ac = spectrum[..., 1:]
    spread = ac.std(axis=-1) if ac.shape[-1] else np.zeros(segments.shape[:-1])
    stats = (
        segments.std(axis=-1),
        segments.max(axis=-1),
        segments.min(axis=-1),
        segments.mean(axis=-1),
        dominant,
        spread,
    )
    out: F64 = np.stack(stats, axis=-1)
    return out


class HapticFeatures(TransformerMixin, BaseEstimator):  # type: ignore[misc]
    """X (segments, channels, samples) -> six haptic features per channel row.

    Output columns are named "<channel/field>:<feature>" (`get_feature_names_out`).
    `rate_hz` is the sampling rate of X's samples.
    """

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        rate_hz: float = 100.0,
        min_frequency_hz: float = 5.0,
    ) -> None:
        self.channel_names = channel_names
        self.rate_hz = rate_hz
        self.min_frequency_hz = min_frequency_hz

    def _check_params(self) -> tuple[str, ...]:
        names = check_channel_names(self.channel_names)
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if not self.min_frequency_hz >= 0:
            raise ValueError(f"min_frequency_hz must be >= 0, got {self.min_frequency_hz}")
        return names

    def fit(self, X: object, y: object = None) -> HapticFeatures:
        names = self._check_params()
        segments = as_segments(X, len(names), type(self).__name__)
        self.n_features_in_ = segments.shape[1] * segments.shape[2]
        return self

    def transform(self, X: object) -> F64:
        check_is_fitted(self)
        segments = as_segments(X, len(self.channel_names), type(self).__name__)
        check_n_features(segments, self.n_features_in_, type(self).__name__)
        feats = haptic_features(segments, float(self.rate_hz), float(self.min_frequency_hz))
        out: F64 = feats.reshape(len(segments), -1)
        return out

    def get_feature_names_out(self, input_features: object = None) -> npt.NDArray[np.str_]:
        check_is_fitted(self)
        names = [f"{c}:{f}" for c in self.channel_names for f in HAPTIC_FEATURES]
        return np.asarray(names, dtype=str)

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags
