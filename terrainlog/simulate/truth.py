"""The ground truth beside a synthetic bag: per-sample terrain and stance, and every stance.

`<name>.truth.parquet` has one row per sample of the common clock: `time_ns` (the header
stamp of that sample's messages), `terrain` (under the body centre), its `softness`,
`stiffness` (N/m), `damping` (N*s/m) and `friction`, the true position (`east_m`,
`north_m`, metres from the start) and `speed_mps`, and `stance_<leg>` (true while that foot
is on the ground).

`<name>.stances.parquet` has one row per stance: `leg`, `start_index` and `end_index` (the
first sample of the stance and the first sample after it), `start_ns` and `end_ns` (their
stamps; end_ns is one period past the last sample for a stance still open at the end),
the terrain under the foot with its attributes, and `complete` (false for a stance cut by
the start or the end of the log).

Both files say `synthetic: true` in their schema metadata, with the simulation parameters.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from terrainlog.simulate.terrains import TerrainLayout

__all__ = ["SimulationTruth", "StanceTracker", "TruthWriter", "load_truth", "truth_paths"]

TRUTH_SUFFIX = ".truth.parquet"
STANCES_SUFFIX = ".stances.parquet"


def truth_paths(bag: Path) -> tuple[Path, Path]:
    """The truth files beside a bag folder (or bag file) named `bag`."""
    stem = bag.name[: -len(".mcap")] if bag.name.endswith(".mcap") else bag.name
    return bag.parent / f"{stem}{TRUTH_SUFFIX}", bag.parent / f"{stem}{STANCES_SUFFIX}"


def _metadata(params: dict[str, Any]) -> dict[bytes, bytes]:
    return {
        b"synthetic": b"true",
        b"generator": b"terrainlog.simulate",
        b"simulation": json.dumps(params, sort_keys=True).encode(),
    }


class TruthWriter:
    """Writes the per-sample truth chunk by chunk."""

    def __init__(self, path: Path, legs: list[str], params: dict[str, Any]) -> None:
        self.path = path
        self.legs = legs
        columns = [
            pa.field("time_ns", pa.int64()),
            pa.field("terrain", pa.dictionary(pa.int32(), pa.string())),
            pa.field("softness", pa.float64()),
            pa.field("stiffness", pa.float64()),
            pa.field("damping", pa.float64()),
            pa.field("friction", pa.float64()),
            pa.field("east_m", pa.float64()),
            pa.field("north_m", pa.float64()),
            pa.field("speed_mps", pa.float64()),
            *(pa.field(f"stance_{leg}", pa.bool_()) for leg in legs),
        ]
        self.schema = pa.schema(columns, metadata=_metadata(params))
        self._writer = pq.ParquetWriter(path, self.schema, compression="zstd")

    def write(
        self,
        *,
        time_ns: npt.NDArray[np.int64],
        layout: TerrainLayout,
        body_patch: npt.NDArray[np.int64],
        east: npt.NDArray[np.float64],
        north: npt.NDArray[np.float64],
        speed: npt.NDArray[np.float64],
        stance: npt.NDArray[np.bool_],
    ) -> None:
        names = pa.array(list(layout.names), pa.string())
        terrain = pa.DictionaryArray.from_arrays(pa.array(body_patch, pa.int32()), names)
        arrays = [
            pa.array(time_ns, pa.int64()),
            terrain,
            *(
                pa.array(layout.column(body_patch, a))
                for a in ("softness", "stiffness", "damping", "friction")
            ),
            pa.array(east),
            pa.array(north),
            pa.array(speed),
            *(pa.array(stance[:, i]) for i in range(len(self.legs))),
        ]
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))

    def close(self) -> None:
        self._writer.close()


@dataclass
class StanceTracker:
    """Follows the stance masks chunk after chunk and collects every stance interval."""

    legs: list[str]
    layout: TerrainLayout
    rows: list[dict[str, Any]] = field(default_factory=list)
    _open: dict[int, tuple[int, int]] = field(default_factory=dict)  # leg -> (start, patch)
    _previous: npt.NDArray[np.bool_] | None = None

    def update(
        self,
        first: int,
        stance: npt.NDArray[np.bool_],
        patch: npt.NDArray[np.int64],
    ) -> None:
        previous = (
            np.zeros(len(self.legs), dtype=bool) if self._previous is None else self._previous
        )
        padded = np.vstack([previous[None, :], stance])
        change = np.diff(padded.astype(np.int8), axis=0)
        for leg in range(len(self.legs)):
            for i in np.flatnonzero(change[:, leg]):
                if change[i, leg] > 0:
                    self._open[leg] = (first + int(i), int(patch[i, leg]))
                else:
                    self._close(leg, first + int(i), complete=True)
        self._previous = stance[-1].copy()

    def _close(self, leg: int, end: int, *, complete: bool) -> None:
        start, patch = self._open.pop(leg)
        terrain = self.layout.terrains[patch]
        self.rows.append(
            {
                "leg": self.legs[leg],
                "start_index": start,
                "end_index": end,
                "terrain": terrain.name,
                "softness": terrain.softness,
                "stiffness": terrain.stiffness,
                "damping": terrain.damping,
                "friction": terrain.friction,
                "complete": complete and start > 0,
            }
        )

    def finish(
        self, samples: int, stamp_of: Any, path: Path, params: dict[str, Any]
    ) -> dict[str, int]:
        """Close the stances still open, write the table; returns the stance count per leg."""
        for leg in sorted(self._open):
            self._close(leg, samples, complete=False)
        rows = sorted(self.rows, key=lambda r: (r["start_index"], self.legs.index(r["leg"])))
        schema = pa.schema(
            [
                pa.field("leg", pa.string()),
                pa.field("start_ns", pa.int64()),
                pa.field("end_ns", pa.int64()),
                pa.field("start_index", pa.int64()),
                pa.field("end_index", pa.int64()),
                pa.field("terrain", pa.string()),
                pa.field("softness", pa.float64()),
                pa.field("stiffness", pa.float64()),
                pa.field("damping", pa.float64()),
                pa.field("friction", pa.float64()),
                pa.field("complete", pa.bool_()),
            ],
            metadata=_metadata(params),
        )
        columns: dict[str, list[Any]] = {name: [] for name in schema.names}
        for row in rows:
            for key, value in row.items():
                columns[key].append(value)
            columns["start_ns"].append(stamp_of(row["start_index"]))
            columns["end_ns"].append(stamp_of(row["end_index"]))
        pq.write_table(pa.Table.from_pydict(columns, schema=schema), path, compression="zstd")
        return {leg: sum(r["leg"] == leg for r in rows) for leg in self.legs}


@dataclass(frozen=True)
class SimulationTruth:
    """The truth of one synthetic log, as Arrow tables."""

    samples: Any  # pyarrow.Table: one row per sample (see the module docstring)
    stances: Any  # pyarrow.Table: one row per stance
    parameters: dict[str, Any]

    @property
    def legs(self) -> list[str]:
        return [
            str(n)[len("stance_") :] for n in self.samples.column_names if n.startswith("stance_")
        ]

    @property
    def time_ns(self) -> npt.NDArray[np.int64]:
        return np.asarray(self.samples.column("time_ns").to_numpy(), dtype=np.int64)

    @property
    def terrain(self) -> npt.NDArray[np.str_]:
        """The terrain under the body at every sample."""
        return np.asarray(self.samples.column("terrain").cast(pa.string()).to_pylist(), dtype=str)

    def stance(self, leg: str) -> npt.NDArray[np.bool_]:
        """Per sample: is this leg's foot on the ground?"""
        return np.asarray(self.samples.column(f"stance_{leg}").to_numpy(), dtype=bool)

    def intervals(self, leg: str) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Start and end (exclusive) sample indices of this leg's stances."""
        rows = self.stances.filter(pc.equal(self.stances.column("leg"), leg))
        return (
            np.asarray(rows.column("start_index").to_numpy(), dtype=np.int64),
            np.asarray(rows.column("end_index").to_numpy(), dtype=np.int64),
        )


def load_truth(source: Any) -> SimulationTruth:
    """The truth of a synthetic log.

    `source` is a `SimulatedLog`, the bag (its rosbag2 folder), or either truth file.
    """
    path = Path(getattr(source, "bag", source))
    if path.name.endswith(TRUTH_SUFFIX):
        samples = path
        stances = path.with_name(path.name[: -len(TRUTH_SUFFIX)] + STANCES_SUFFIX)
    elif path.name.endswith(STANCES_SUFFIX):
        stances = path
        samples = path.with_name(path.name[: -len(STANCES_SUFFIX)] + TRUTH_SUFFIX)
    else:
        samples, stances = truth_paths(path)
    for p in (samples, stances):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such truth file (was {path} made by simulate?)")
    table = pq.read_table(samples)
    meta = table.schema.metadata or {}
    params = json.loads(meta.get(b"simulation", b"{}"))
    return SimulationTruth(table, pq.read_table(stances), params)
