"""rocket-spectral: MiniRocket's ridge head and a spectral-cnn network, fused (torch).

The training segments are split once, by run (`val_fraction` of them as whole runs, as the
networks' early stopping splits): on the inner training part a MiniRocket transform (aeon's
`_static_fit`: `n_kernels` features) with features scaled (no centring) and a ridge head
(`RidgeClassifierCV` over ten alphas from 1e-3 to 1e3, as `minirocket`), and one
spectral-cnn network (log spectra, its own early stopping on an inner split of that part)
are fitted. On the held-out runs the fused probabilities

    p = w * p_network + (1 - w) * softmax(T * ridge decision)

are scored for w in 0, 0.1, ..., 1 and T in 1, 3, 10, 30; the most accurate pair is kept
(ties: the w nearest 0.5, then the higher w and T). With `refit` (the default) both parts
are then fitted again on every training segment (the network with its own early stopping
split) and fused with that pair; without it the parts fitted on the inner training part
are kept. The outer test fold is never looked at.

Persisted as safetensors + JSON like the other networks: MiniRocket's parameters (channel
combinations, dilations, features per dilation, biases), the scaler and ridge weights, the
network's weights and statistics as tensors; w and T in the JSON. After fit: `curves_`
(the network's), `fusion_weight_`, `temperature_`, `inner_accuracy_` (of the pair kept
on the held-out runs: fused, network alone, ridge alone).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from terrainlog.features.segments import F64
from terrainlog.models.declare import STANDARDISE, Param, below_one, non_negative, positive
from terrainlog.models.learned import EarlyStopping, LearnedClassifier, check_positive_integers

__all__ = ["RocketSpectralClassifier"]


@dataclass(eq=False, repr=False, kw_only=True)
class RocketSpectralClassifier(LearnedClassifier, EarlyStopping):
    """rocket-spectral: MiniRocket + ridge and a spectral conv net, fused by a weight chosen
    on held-out runs (see the module)."""

    _fitted_json = ("curves_", "fusion_weight_", "temperature_", "inner_accuracy_")
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "n_kernels": Param(int, "MiniRocket features", positive),
        "max_dilations_per_kernel": Param(
            int, "MiniRocket's dilations per kernel at most", positive
        ),
        "bin_pool": Param(int, "spectrum bins averaged into one", positive),
        "width": Param(int, "channels of the four conv layers", positive),
        "hidden": Param(int, "units of the first fully connected layer", positive),
        "weight_decay": Param(float, "AdamW's weight decay", non_negative),
        "val_fraction": Param(
            float,
            "share of the segments (whole runs) held out for the fusion",
            positive,
            below_one,
        ),
        "refit": Param(bool, "fit both parts again on every training run after the fusion"),
        "gain": Param(
            float, "random gain per channel on the log spectra, within +- this", non_negative
        ),
        "jitter": Param(float, "Gaussian jitter on the standardised log spectra", non_negative),
        "standardise": STANDARDISE,
    }
    _tags: ClassVar[dict[str, Any]] = {"standardise": True}

    n_kernels: int = 10_000
    max_dilations_per_kernel: int = 32
    bin_pool: int = 2
    width: int = 24
    hidden: int = 64
    weight_decay: float = 1e-4
    refit: bool = True
    gain: float = 0.2
    jitter: float = 0.1
    standardise: bool = True

    def _check_params(self) -> None:
        super()._check_params()
        self._check_early_stopping()
        names = ("n_kernels", "max_dilations_per_kernel", "bin_pool", "width", "hidden")
        check_positive_integers(self, *names)
        if not isinstance(self.refit, (bool, np.bool_)):
            raise ValueError(f"refit must be true or false, got {self.refit!r}")
        if not self.lr > 0 or self.weight_decay < 0 or self.gain < 0 or self.jitter < 0:
            raise ValueError("lr must be positive; weight_decay, gain, jitter not negative")

    def _prepare(self, segments: F64) -> F64:
        """Segments padded (their last sample repeated) to 32 * `bin_pool` samples, so the
        network's four max-pools keep a bin."""
        short = 32 * int(self.bin_pool) - segments.shape[2]
        if short <= 0:
            return segments
        padded: F64 = np.pad(segments, ((0, 0), (0, 0), (0, short)), mode="edge")
        return padded

    def _model_class(self) -> type:
        from terrainlog.models.network_models import RocketSpectralModel

        return RocketSpectralModel

    def _after_fit(self) -> None:
        super()._after_fit()
        extra = self.model_.extra_json
        self.fusion_weight_: float = float(extra["fusion_weight"])
        self.temperature_: float = float(extra["temperature"])
        self.inner_accuracy_: dict[str, float] = dict(extra["inner_accuracy"])
