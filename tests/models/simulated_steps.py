"""Stances of a simulated hexapod as X, y: simulate, ingest, cut contacts, read them back.

Every stance of every leg becomes one segment of the leg's own fields, renamed to one foot
"foot" (and its joints "foot_<joint>"), resampled to a fixed length; its label is the terrain
the simulator put under that foot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow.parquet as pq

from terrainlog.cli import main
from terrainlog.segment.reader import SegmentReader
from terrainlog.simulate import simulate
from terrainlog.store import Store

LENGTH = 64
JOINT = "femur"


def _fields(leg: str) -> dict[str, list[str]]:
    return {
        "wrench": [f"{leg}.force.x", f"{leg}.force.z", f"{leg}.torque.y"],
        "taxels": [f"{leg}.normal_{i}" for i in range(6)] + [f"{leg}.shear"],
        "leg_accel": [f"{leg}.x", f"{leg}.z"],
        "joints": [f"{leg}_{JOINT}.velocity", f"{leg}_{JOINT}.current", f"{leg}_{JOINT}.effort"],
    }


def channel_names() -> tuple[str, ...]:
    return tuple(
        f"{channel}/{field.replace('lf', 'foot', 1)}"
        for channel, fields in _fields("lf").items()
        for field in fields
    )


def _terrain_of(stances: dict[str, npt.NDArray[np.int64]], labels: list[str], row: dict) -> str:  # type: ignore[type-arg]
    starts = stances[row["member"]]
    k = int(np.searchsorted(starts, row["start_index"] + row["sample_count"] // 2, "right")) - 1
    return labels[k]


def simulated_steps(
    tmp: Path, duration_s: float = 60.0, seed: int = 1
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.str_]]:
    """X (stances, channels, LENGTH) and the terrain of each stance."""
    log = simulate(tmp / "sim", duration_s=duration_s, seed=seed)
    store = tmp / "store"
    args = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(store)]
    assert main([*args, "--no-progress", "--jobs", "1"]) == 0
    truth = pq.read_table(log.stances).to_pandas().sort_values("start_index")
    starts = {leg: g.start_index.to_numpy() for leg, g in truth.groupby("leg")}
    terrains = {leg: g.terrain.astype(str).tolist() for leg, g in truth.groupby("leg")}
    opened = Store.open(store)
    reader = SegmentReader(opened)
    rows = [
        r
        for r in opened.segments_table().to_pylist()
        if r["kind"] == "contact" and '"force_threshold"' in r["params"]
    ]
    xs, ys = [], []
    for row in rows:
        leg = row["member"]
        seg = reader.read(row, dict(_fields(leg)), resample_to=LENGTH)  # type: ignore[arg-type]
        xs.append(seg.values)
        ys.append(_terrain_of(starts, terrains[leg], row))
    return np.stack(xs), np.asarray(ys)
