"""Evaluation: metrics over run-wise folds, and reports."""

from terrainlog.evaluation.metrics import ClassMetrics, Metrics, score

__all__ = ["ClassMetrics", "Metrics", "score"]
