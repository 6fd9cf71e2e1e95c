"""spectral-cnn: a small conv net over the log spectra of windows, in torch.

Each window (minus its per-channel mean) is Fourier transformed; the log magnitudes of bins
1 .. n/2, averaged in groups of `bin_pool`, form one row per channel, standardised per
channel on the training windows. SAIL-R's conv trunk (four conv layers of `width`, kernel
5, ReLU, max-pool /2, dropout) runs along the frequency axis, so a bin keeps its place
coarsely; the windows' per-channel means and standard deviations (standardised) join the
learned features before two fully connected layers. Training: AdamW, cross-entropy,
augmentation of the log spectra (a random gain per channel within +- `gain`, Gaussian
jitter of `jitter`), early stopping on an inner validation split grouped by run.
`n_models` networks, each with its own seed and inner split, are averaged.

Every choice is a fixed default or made on the inner split of the training runs. After
fit: `curves_`, one entry per network.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from terrainlog.models.declare import Param, non_negative, positive
from terrainlog.models.learned import EarlyStopping, LearnedClassifier, check_positive_integers

__all__ = ["SpectralCNNClassifier"]


@dataclass(eq=False, repr=False, kw_only=True)
class SpectralCNNClassifier(LearnedClassifier, EarlyStopping):
    """spectral-cnn: an ensemble of conv nets over log spectra (see the module)."""

    _fitted_json = ("curves_",)
    _tags: ClassVar[dict[str, Any]] = {"min_samples": 32}
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "bin_pool": Param(int, "spectrum bins averaged into one", positive),
        "width": Param(int, "channels of the four conv layers", positive),
        "hidden": Param(int, "units of the first fully connected layer", positive),
        "weight_decay": Param(float, "AdamW's weight decay", non_negative),
        "n_models": Param(
            int, "networks (own seed and inner split) whose softmax is averaged", positive
        ),
        "gain": Param(
            float, "random gain per channel on the log spectra, within +- this", non_negative
        ),
        "jitter": Param(float, "Gaussian jitter on the standardised log spectra", non_negative),
    }

    bin_pool: int = 1
    width: int = 24
    hidden: int = 64
    weight_decay: float = 1e-4
    n_models: int = 5
    gain: float = 0.2
    jitter: float = 0.1

    def _check_params(self) -> None:
        super()._check_params()
        self._check_early_stopping()
        check_positive_integers(self, "bin_pool", "width", "hidden", "n_models")
        if not self.lr > 0 or self.weight_decay < 0 or self.gain < 0 or self.jitter < 0:
            raise ValueError("lr must be positive; weight_decay, gain, jitter not negative")

    def _model_class(self) -> type:
        from terrainlog.models.network_models import SpectralModel

        return SpectralModel
