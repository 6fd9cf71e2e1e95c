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

from typing import Any

import numpy as np

from terrainlog.features.segments import F64
from terrainlog.models.learned import LearnedClassifier, seed_of

__all__ = ["RocketSpectralClassifier"]


class RocketSpectralClassifier(LearnedClassifier):
    """rocket-spectral: MiniRocket + ridge and a spectral conv net, fused by a weight chosen
    on held-out runs (see the module)."""

    registry_name = "rocket-spectral"
    _fitted_json = ("curves_", "fusion_weight_", "temperature_", "inner_accuracy_")

    def __init__(
        self,
        channel_names: tuple[str, ...] = (),
        *,
        n_kernels: int = 10_000,
        max_dilations_per_kernel: int = 32,
        bin_pool: int = 2,
        width: int = 24,
        hidden: int = 64,
        dropout: float = 0.5,
        lr: float = 1e-3,
        weight_decay: float = 1e-4,
        batch_size: int = 64,
        max_epochs: int = 60,
        patience: int = 10,
        val_fraction: float = 0.2,
        refit: bool = True,
        gain: float = 0.2,
        jitter: float = 0.1,
        device: str = "auto",
        random_state: Any = 0,
    ) -> None:
        self.channel_names = channel_names
        self.n_kernels = n_kernels
        self.max_dilations_per_kernel = max_dilations_per_kernel
        self.bin_pool = bin_pool
        self.width = width
        self.hidden = hidden
        self.dropout = dropout
        self.lr = lr
        self.weight_decay = weight_decay
        self.batch_size = batch_size
        self.max_epochs = max_epochs
        self.patience = patience
        self.val_fraction = val_fraction
        self.refit = refit
        self.gain = gain
        self.jitter = jitter
        self.device = device
        self.random_state = random_state

    def _check_params(self) -> None:
        super()._check_params()
        names = ("n_kernels", "max_dilations_per_kernel", "bin_pool", "width", "hidden",
                 "batch_size", "max_epochs", "patience")  # fmt: skip
        for name in names:
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0 <= self.dropout < 1 or not 0 < self.val_fraction < 1:
            raise ValueError("dropout must be in [0, 1) and val_fraction in (0, 1)")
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

    def _model_settings(self) -> dict[str, Any]:
        settings = super()._model_settings()
        settings["random_state"] = seed_of(self.random_state)
        return settings

    def _after_fit(self) -> None:
        extra = self.model_.extra_json
        self.curves_: list[dict[str, Any]] = extra["curves"]
        self.fusion_weight_: float = float(extra["fusion_weight"])
        self.temperature_: float = float(extra["temperature"])
        self.inner_accuracy_: dict[str, float] = dict(extra["inner_accuracy"])
