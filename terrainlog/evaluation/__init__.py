"""Evaluation: metrics over run-wise folds, and reports."""

from terrainlog.evaluation.calibration import (
    BINS,
    ReliabilityBin,
    expected_calibration_error,
    reliability,
)
from terrainlog.evaluation.metrics import ClassMetrics, Metrics, score
from terrainlog.evaluation.transitions import Switch, switch_delays

__all__ = [
    "BINS",
    "ClassMetrics",
    "Metrics",
    "ReliabilityBin",
    "Switch",
    "expected_calibration_error",
    "reliability",
    "score",
    "switch_delays",
]
