"""resnet1d: a small time-series ResNet in torch, trained with augmentation, for windows.

The residual network of Wang et al. (2017) for time series, narrowed for a CPU: three
blocks of three 1D convolutions (kernels 7, 5, 3; batch norm; ReLU; a 1x1 shortcut), widths
`width`, 2 `width`, 2 `width`, global average pooling, dropout and a linear terrain head. X is
standardised per channel (statistics of the training segments). Training: AdamW, cross-entropy,
augmentation of each batch (a random circular shift of up to `shift` of the window, amplitude
scaled by a factor within 1 +- `scale`, Gaussian jitter of `jitter` standard deviations), early
stopping on an inner validation split grouped by run (the weights of the best validation loss
kept). `n_models` networks, each with its own seed and inner split, are averaged. With
`downsample` k > 1, each window is first averaged over blocks of k samples (a cheaper
network for signals sampled faster than they vary).

Every choice is fixed here or made on the inner split of the training runs; nothing looks at
the outer test fold. After fit: `curves_`, one entry per network.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from terrainlog.models.declare import Param, non_negative, positive
from terrainlog.models.learned import EarlyStopping, LearnedClassifier, check_positive_integers

__all__ = ["ResNetClassifier"]


@dataclass(eq=False, repr=False, kw_only=True)
class ResNetClassifier(LearnedClassifier, EarlyStopping):
    """resnet1d: an ensemble of small 1D ResNets with augmentation (see the module)."""

    _fitted_json = ("curves_",)
    _tags: ClassVar[dict[str, Any]] = {"min_samples": 8}
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "width": Param(int, "channels of the first block (then twice that)", positive),
        "dropout": Param(float, "dropout before the head"),
        "weight_decay": Param(float, "AdamW's weight decay", non_negative),
        "n_models": Param(
            int, "networks (own seed and inner split) whose softmax is averaged", positive
        ),
        "downsample": Param(
            int, "average each window over blocks of this many samples first", positive
        ),
        "shift": Param(float, "random circular time shift, up to this share of a window"),
        "scale": Param(float, "random amplitude factor within 1 +- this", non_negative),
        "jitter": Param(float, "Gaussian jitter in standard deviations of a channel", non_negative),
    }

    width: int = 32
    dropout: float = 0.2
    weight_decay: float = 1e-4
    n_models: int = 1
    downsample: int = 1
    shift: float = 0.1
    scale: float = 0.1
    jitter: float = 0.05

    def _check_params(self) -> None:
        super()._check_params()
        self._check_early_stopping()
        check_positive_integers(self, "width", "n_models", "downsample")
        if not self.lr > 0 or self.weight_decay < 0:
            raise ValueError("lr must be positive and weight_decay not negative")
        if not 0 <= self.shift < 1 or self.scale < 0 or self.jitter < 0:
            raise ValueError("shift must be in [0, 1), scale and jitter not negative")

    def _model_class(self) -> type:
        from terrainlog.models.network_models import ResNetModel

        return ResNetModel
