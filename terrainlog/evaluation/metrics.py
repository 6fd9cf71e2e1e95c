"""Classification metrics, in the layout of SherpaTT's table 7."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["ClassMetrics", "Metrics", "score"]


@dataclass(frozen=True)
class ClassMetrics:
    label: str
    support: int
    precision: float
    recall: float
    specificity: float
    f1: float


@dataclass(frozen=True)
class Metrics:
    accuracy: float
    macro_f1: float
    classes: tuple[str, ...]
    confusion: tuple[tuple[int, ...], ...]  # rows: true class, columns: predicted
    per_class: tuple[ClassMetrics, ...]

    @property
    def averaged(self) -> tuple[str, ...]:
        """The classes macro-F1 averages: those with a scored segment (support > 0)."""
        return tuple(c.label for c in self.per_class if c.support > 0)

    @property
    def unaveraged(self) -> tuple[str, ...]:
        """The classes macro-F1 leaves out: none of their segments was scored."""
        return tuple(c.label for c in self.per_class if c.support == 0)

    def macro_scope(self) -> str:
        """'' when macro-F1 averages every class; else ' over 2 of 3 classes (sand not
        scored)', to follow the macro-F1 figure."""
        left = self.unaveraged
        if not left:
            return ""
        return (
            f" over {len(self.averaged)} of {len(self.classes)} classes "
            f"({', '.join(left)} not scored)"
        )

    def as_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> Metrics:
        return cls(
            accuracy=raw["accuracy"],
            macro_f1=raw["macro_f1"],
            classes=tuple(raw["classes"]),
            confusion=tuple(tuple(r) for r in raw["confusion"]),
            per_class=tuple(ClassMetrics(**c) for c in raw["per_class"]),
        )


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else 0.0


def score(y_true: npt.ArrayLike, y_pred: npt.ArrayLike, classes: tuple[str, ...]) -> Metrics:
    """Accuracy, macro-F1 and per-class precision, recall, specificity and F1.

    `y_true` and `y_pred` are class indices into `classes`.
    """
    t = np.asarray(y_true, dtype=np.int64)
    p = np.asarray(y_pred, dtype=np.int64)
    k = len(classes)
    confusion = np.zeros((k, k), dtype=np.int64)
    np.add.at(confusion, (t, p), 1)
    total = int(confusion.sum())
    per_class = []
    for i, label in enumerate(classes):
        tp = int(confusion[i, i])
        fn = int(confusion[i].sum()) - tp
        fp = int(confusion[:, i].sum()) - tp
        tn = total - tp - fn - fp
        precision, recall = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
        per_class.append(
            ClassMetrics(
                label=label,
                support=tp + fn,
                precision=precision,
                recall=recall,
                specificity=_ratio(tn, tn + fp),
                f1=_ratio(2 * precision * recall, precision + recall),
            )
        )
    present = [c for c in per_class if c.support > 0]
    return Metrics(
        accuracy=_ratio(int(np.trace(confusion)), total),
        macro_f1=float(np.mean([c.f1 for c in present])) if present else 0.0,
        classes=classes,
        confusion=tuple(tuple(int(v) for v in row) for row in confusion),
        per_class=tuple(per_class),
    )
