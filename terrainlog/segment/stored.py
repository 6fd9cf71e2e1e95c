"""`terrainlog segment`: another segmentation of logs already in the store.

Reads the normalised MCAP objects and appends to the segments table only: the objects are
never rewritten, so their hashes (and everything that points at them) stay valid.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from terrainlog.errors import TerrainlogError
from terrainlog.normalized import NormalizedLog
from terrainlog.normalized.format import META_LOG
from terrainlog.segment.detectors import SegmentationError
from terrainlog.segment.run import SegmentRow, segment_log
from terrainlog.segment.signals import ArraySignals, needed_channels
from terrainlog.segment.spec import SegmentSpec
from terrainlog.store import Store

__all__ = ["SegmentOutcome", "segment_stored"]


@dataclass
class SegmentOutcome:
    log_id: str
    name: str
    segments: int = 0
    added: int = 0
    error: str | None = None
    rows: list[SegmentRow] = field(default_factory=list, repr=False)


def _signals(log: NormalizedLog, spec: SegmentSpec) -> ArraySignals:
    signals = ArraySignals(log.rate_hz, log.sample_count, log.clock_start_ns)
    for name in needed_channels(spec) | {"source_label", "travel"}:
        if name in log.channels:
            samples = log.read(name)
            signals.channels[name] = (samples.fields, samples.values, samples.valid)
    return signals


def segment_stored(
    store: Store,
    spec: SegmentSpec,
    log_ids: list[str] | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> list[SegmentOutcome]:
    """Segment every log (or those named) with `spec` and append the new segments;
    `on_step` is told (logs done, logs in all) as each log is cut."""
    rows = store.logs_table().to_pylist()
    if log_ids:
        unknown = [i for i in log_ids if not any(r["log_id"].startswith(i) for r in rows)]
        if unknown:
            raise TerrainlogError(f"{store.root}: no log with id {unknown[0]!r}")
        rows = [r for r in rows if any(r["log_id"].startswith(i) for i in log_ids)]
    outcomes = []
    for row in sorted(rows, key=lambda r: r["name"]):
        outcome = SegmentOutcome(row["log_id"], row["name"])
        try:
            with store.open_log(row) as log:
                signals = _signals(log, spec)
                names = json.loads(log.metadata.get(META_LOG, {}).get("label_names", "{}"))
            codes = None
            if "source_label" in signals.channels:
                _f, values, valid = signals.channels["source_label"]
                codes = np.where(valid, values[0], np.nan)
            travel = signals.channels.get("travel")
            outcome.rows = segment_log(
                signals,
                spec,
                row["log_id"],
                distance=None if travel is None else travel[1][0],
                label_codes=codes,
                label_names=names.get("source_label"),
                terrain=row["terrain"],
            )
            outcome.segments = len(outcome.rows)
        except (SegmentationError, TerrainlogError) as exc:
            outcome.error = f"{row['name']} ({row['log_id']}): {exc}"
        outcomes.append(outcome)
        if on_step:
            on_step(len(outcomes), len(rows))
    before = store.segment_ids()
    fresh = [r.as_row() for o in outcomes for r in o.rows]
    store.add_segments(fresh, f"segment {spec.kind} on {len(outcomes)} logs")
    for o in outcomes:
        o.added = sum(r.segment_id not in before for r in o.rows)
    return outcomes
