"""The store the spans and review browser tests share: one 40 s CSV log of two signals at
100 Hz, cut into windows of 2 s (200 samples), so that a span's windows are known exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ingest_cli

__all__ = ["RATE_HZ", "WINDOW_SAMPLES", "window_store"]

RATE_HZ = 100
WINDOW_SAMPLES = 200
DURATION_S = 40

PROFILE = """\
name: ui-spans-review
robot: test
description: two signals at 100 Hz in 2 s windows (label UI spans and review tests)
format: csv
rate_hz: 100
csv:
  files:
    run:
      pattern: 'run_(?P<run>\\d+)\\.csv'
      required: true
      time: {column: time, unit: s}
channels:
  imu:
    from: {file: run}
    fields:
      linear_acceleration.x: {column: ax, unit: 'm/s^2'}
  wheels:
    from: {file: run}
    fields:
      left.current: {column: current, unit: A}
segments:
  - kind: window
    length_s: 2.0
    stride_s: 2.0
"""


def window_store(factory: pytest.TempPathFactory, name: str) -> Path:
    """A store of one log (`runs/01`) of `DURATION_S` s cut into 2 s windows."""
    out = factory.mktemp(name)
    runs = out / "runs"
    runs.mkdir()
    t = np.arange(DURATION_S * RATE_HZ) / RATE_HZ
    np.savetxt(
        runs / "run_01.csv",
        np.column_stack([t, np.sin(t * 0.7), 2.0 + np.cos(t * 1.3)]),
        fmt="%.5f",
        delimiter=",",
        header="time,ax,current",
        comments="",
    )
    profile = out / "spans-review.yaml"
    profile.write_text(PROFILE)
    root = out / "store"
    assert ingest_cli(str(runs), "--profile", str(profile), "--store", str(root)) == 0
    return root
