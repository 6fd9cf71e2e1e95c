"""sailr-cnn: SAIL-R's 1D CNN on per-step segments (seed 001), in torch.

Each step is resampled to `length` (69) samples and standardised per channel; four conv
layers (input channels to `width` (24), then 24), kernel 5, stride 1, zero padding, ReLU and
max-pool /2 after each, dropout 0.5, then two fully connected layers with ReLU between; Adam
(lr 1e-4), cross-entropy. Variants (`features`), as the seed's Table 2:

| features | the first FC layer gets |
|---|---|
| raw | the learned features only |
| all | learned + SAIL-R's hand features (`sailr-svm-puk`'s, median-imputed, standardised) |
| control | learned + the control-input features only (motor RPM and current of the foot) |

Two heads share the convolutions and the first FC layer: the terrain and the taxonomy's
higher-level class (`class_head`: "builtin", the builtin taxonomy's classes; "none"; or
"terrain=class,..." pairs; `class_head_of(taxonomy, labels)` gives the pairs of a store's
taxonomy). Training labels with no class leave the class head out of their loss; with fewer
than two classes among the labels there is no class head. Early stopping on
an inner validation split grouped by run (`val_fraction` of the segments, whole runs); the
weights of the epoch with the lowest validation loss are kept.

After fit: `curves_` (per-epoch training and validation loss, validation accuracy, the
epoch kept), `feature_names_` (the hand features used), `class_classes_` (the class head's
classes, empty without one); `predict_class(X)` gives the class head's predictions.
Deterministic on CPU for a `random_state`; a CUDA device is used when present (`device`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from terrainlog.features.segments import F64
from terrainlog.models.declare import RATE_DOC, Check, Param, at_least, one_of, positive
from terrainlog.models.learned import EarlyStopping, LearnedClassifier, check_positive_integers

__all__ = ["FEATURE_VARIANTS", "SailRCNNClassifier", "class_head_of", "class_mapping"]

FEATURE_VARIANTS = ("raw", "all", "control")


def class_mapping(spec: str) -> dict[str, str] | None:
    """The terrain -> class map `class_head` names: None for "builtin" (look terrains up in
    the builtin taxonomy), {} for "none", or the pairs of "terrain=class,..."."""
    text = spec.strip()
    if text == "builtin":
        return None
    if text in {"none", ""}:
        return {}
    pairs: dict[str, str] = {}
    for item in text.split(","):
        terrain, sep, name = item.partition("=")
        if not sep or not terrain.strip() or not name.strip():
            raise ValueError(
                f"class_head must be builtin, none or terrain=class pairs, got {spec!r}"
            )
        pairs[terrain.strip()] = name.strip()
    return pairs


def _mapping_ok(spec: str) -> bool:
    class_mapping(spec)  # a ValueError where it is not one
    return True


def class_head_of(taxonomy: Any, labels: Iterable[str]) -> str:
    """The `class_head` value that gives `labels` their class in `taxonomy` (a store's
    `Taxonomy`): "terrain=class,..." pairs of the labels it classifies (terrains it lacks or
    leaves unclassified get no class), or "none" where fewer than two classes remain."""
    from terrainlog.labels.taxonomy import UNCLASSIFIED

    pairs = {}
    for label in sorted({str(v) for v in labels}):
        found = taxonomy.class_of(label)
        if found and found != UNCLASSIFIED:
            pairs[label] = found
    if len(set(pairs.values())) < 2:
        return "none"
    return ",".join(f"{terrain}={name}" for terrain, name in pairs.items())


def _class_of(labels: npt.NDArray[Any], spec: str) -> list[str | None]:
    mapping = class_mapping(spec)
    if mapping is None:
        from terrainlog.labels.taxonomy import UNCLASSIFIED, builtin_taxonomy

        taxonomy = builtin_taxonomy()
        found = [taxonomy.class_of(str(label)) for label in labels]
        return [None if c == UNCLASSIFIED else c for c in found]
    return [mapping.get(str(label)) for label in labels]


@dataclass(eq=False, repr=False, kw_only=True)
class SailRCNNClassifier(LearnedClassifier, EarlyStopping):
    """sailr-cnn: SAIL-R's 1D CNN with a terrain and a class head (see the module)."""

    _fitted_json = ("curves_", "feature_names_", "class_classes_")
    _parameter_constraints: ClassVar[dict[str, Param]] = {
        "features": Param(
            str,
            "hand features before the first FC layer: raw, all, control",
            one_of(*FEATURE_VARIANTS),
        ),
        "class_head": Param(
            str,
            "higher-level class head: builtin (taxonomy), none, or terrain=class,...",
            Check(_mapping_ok, "builtin, none, or terrain=class,..."),
        ),
        "length": Param(int, "samples each step is resampled to", at_least(16)),
        "width": Param(int, "channels of the four conv layers", positive),
        "hidden": Param(int, "units of the first fully connected layer", positive),
        "lr": Param(float, "Adam's learning rate", positive),
        "rate_hz": Param(float, RATE_DOC + "; for the hand features", positive),
        "drive_joint": Param(str, "suffix naming foot f's motor: joints/<f><drive_joint>"),
    }

    features: str = "raw"
    class_head: str = "builtin"
    length: int = 69
    width: int = 24
    hidden: int = 64
    lr: float = 1e-4
    batch_size: int = 32
    max_epochs: int = 200
    patience: int = 20
    rate_hz: float = 100.0
    drive_joint: str = ""

    def _check_params(self) -> None:
        super()._check_params()
        if self.features not in FEATURE_VARIANTS:
            raise ValueError(
                f"features must be one of {', '.join(FEATURE_VARIANTS)}, got {self.features!r}"
            )
        class_mapping(self.class_head)
        check_positive_integers(self, "length", "width", "hidden")
        self._check_early_stopping()
        if self.length < 16:
            raise ValueError(f"length must be at least 16 (four max-pools), got {self.length}")
        if not self.lr > 0 or not self.rate_hz > 0:
            raise ValueError("lr and rate_hz must be positive")
        if self.features != "raw":
            from terrainlog.features.steps import StepFeatures

            StepFeatures(self.channel_names, self.rate_hz, self.drive_joint)._channels()

    def _model_class(self) -> type:
        from terrainlog.models.network_models import SailRCNNModel

        return SailRCNNModel

    def _targets(self, codes: npt.NDArray[np.intp]) -> dict[str, npt.NDArray[np.intp]]:
        classes = _class_of(self.classes_, self.class_head)
        named = sorted({c for c in classes if c is not None})
        self.class_classes_: list[str] = named if len(named) >= 2 else []
        if not self.class_classes_:
            return {"terrain": codes}
        index = {c: i for i, c in enumerate(self.class_classes_)}
        per_terrain = np.asarray([index.get(c, -1) if c else -1 for c in classes], dtype=np.intp)
        return {"terrain": codes, "class": per_terrain[codes]}

    def _after_fit(self) -> None:
        super()._after_fit()
        self.feature_names_: list[str] = list(self.model_.extra_json["feature_names"])

    def predict_class(self, X: object) -> npt.NDArray[np.str_]:
        """The class head's prediction for each segment (a ValueError without a class head)."""
        segments = self._checked(X)
        if not self.class_classes_:
            raise ValueError("this sailr-cnn has no class head (fewer than two classes known)")
        probs = self.model_.head_probabilities(segments, "class")
        out: npt.NDArray[np.str_] = np.asarray(self.class_classes_)[np.argmax(probs, axis=1)]
        return out

    def _prepare(self, segments: F64) -> F64:
        return segments
