"""Segmentation throughput of every detector, against a plain numpy pass over the same samples.

Two data sets:
  * the whole shared BorealTC set (distance patches and windows; it has no legs), read from
    normalised MCAP after an ingest into a scratch store;
  * one SYNTHETIC hour of a hexapod at 200 Hz (force-threshold and accelerometer-sign
    contacts, and windows), generated with terrainlog.simulate's signal model straight into
    arrays (writing and ingesting a 2.5 GB bag would only measure the bag path again).

Samples are clock samples (time steps) of the log; the baseline is one vectorised pass over
the detector's input (a comparison or a cumulative sum), so the ratio says how far each
detector is from touching its data once. Figures are printed and written to
bench/out/segment_throughput.json; nothing is asserted.

    python bench/segment_throughput.py [--borealtc PATH] [--minutes 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import DEFAULT_BOREALTC, best_of, machine, print_table, write_json

from terrainlog.segment import (
    ArraySignals,
    ContactSpec,
    PatchSpec,
    SegmentSpec,
    WindowSpec,
    segment_log,
)

HUSKY_PATCH = PatchSpec(speed_fields=("left.linear_speed", "right.linear_speed"))
WINDOW = WindowSpec(length_s=2.56, stride_s=1.28)
FORCE = ContactSpec(rule="force_threshold", channel="wrench", field="force.z", high=3.0, low=1.5)
ACCEL = ContactSpec(
    rule="accel_sign", channel="leg_accel", field="x", window=5, savgol_window=9, savgol_order=3
)


def borealtc_signals(folder: Path, scratch: Path) -> list[ArraySignals]:
    from terrainlog.ingest import discover, ingest
    from terrainlog.normalized import NormalizedLog
    from terrainlog.profiles import load_profile
    from terrainlog.store import Store

    profile = load_profile("husky-borealtc")
    store = Store.open(scratch / "store", create=True)
    ingest(store, discover([folder], profile), profile, jobs=2)
    out = []
    for row in store.logs_table().to_pylist():
        with NormalizedLog(store.objects.path_of(row["object_sha256"])) as log:
            wheels = log.read("wheels")
            signals = ArraySignals(log.rate_hz, log.sample_count, log.clock_start_ns)
            signals.channels["wheels"] = (wheels.fields, wheels.values, wheels.valid)
            out.append(signals)
    return out


def hexapod_hour(minutes: float, seed: int = 0) -> ArraySignals:
    """Force z and leg accelerometer x of every leg, from the simulator's signal model."""
    from terrainlog.simulate.gait import ROBOTS
    from terrainlog.simulate.sensors import Scenario
    from terrainlog.simulate.terrains import terrain_layout

    robot, rate = ROBOTS["hexapod"], 200.0
    duration = minutes * 60.0
    scenario = Scenario.build(
        robot,
        duration_s=duration,
        rate_hz=rate,
        gait_hz=robot.gait_hz,
        duty=robot.duty,
        speed_mps=robot.speed_mps,
        noise=1.0,
        seed=seed,
        layout_of=lambda length, rng: terrain_layout(length, 3.0, None, rng),
    )
    n = round(duration * rate)
    legs = robot.leg_names
    force = np.empty((len(legs), n))
    accel = np.empty((len(legs), n))
    chunk = round(60 * rate)
    for first in range(0, n, chunk):
        count = min(chunk, n - first)
        sig = scenario.signals(first, count, np.random.default_rng([seed, first]))
        force[:, first : first + count] = sig.force[:, :, 2].T
        accel[:, first : first + count] = sig.leg_accel[:, :, 0].T
    valid = np.ones(n, dtype=bool)
    return ArraySignals(
        rate,
        n,
        0,
        {
            "wrench": ([f"{leg}.force.z" for leg in legs], force, valid),
            "leg_accel": ([f"{leg}.x" for leg in legs], accel, valid),
        },
    )


def run(logs: list[ArraySignals], spec: SegmentSpec, repeat: int) -> tuple[float, int]:
    seconds, counts = best_of(repeat, lambda: [len(segment_log(s, spec, "bench")) for s in logs])
    return seconds, sum(counts)


def baseline(logs: list[ArraySignals], spec: SegmentSpec, repeat: int) -> float:
    """One vectorised pass over each detector's input."""

    def touch() -> None:
        for s in logs:
            if isinstance(spec, ContactSpec):
                for _names, values, _valid in [s.channels[spec.channel]]:
                    np.count_nonzero(values > spec.high)
            elif isinstance(spec, PatchSpec):
                _names, values, _valid = s.channels["wheels"]
                np.cumsum(np.abs(values[2:4].mean(axis=0)))
            else:
                np.arange(0, s.sample_count, round(spec.stride_s * s.rate_hz))

    seconds, _ = best_of(repeat, touch)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--minutes", type=float, default=60.0, help="synthetic hexapod length")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    rows, result = [], {"machine": machine(), "args": {k: str(v) for k, v in vars(args).items()}}
    with tempfile.TemporaryDirectory(prefix="terrainlog-segbench-") as scratch:
        t0 = time.perf_counter()
        boreal = borealtc_signals(args.borealtc, Path(scratch))
        print(f"BorealTC: {len(boreal)} logs ingested and read in {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    hexapod = hexapod_hour(args.minutes)
    print(
        f"SYNTHETIC hexapod: {args.minutes:g} min at 200 Hz generated in "
        f"{time.perf_counter() - t0:.1f} s"
    )

    cases = [
        ("BorealTC", "patch 0.3 m", boreal, HUSKY_PATCH),
        ("BorealTC", "window 2.56 s", boreal, WINDOW),
        ("hexapod (synthetic)", "contact force_threshold", [hexapod], FORCE),
        ("hexapod (synthetic)", "contact accel_sign", [hexapod], ACCEL),
        ("hexapod (synthetic)", "window 2.56 s", [hexapod], WINDOW),
    ]
    for data, name, logs, spec in cases:
        samples = sum(s.sample_count for s in logs)
        members = 1 if not isinstance(spec, ContactSpec) else len(logs[0].fields(spec.channel))
        seconds, segments = run(logs, spec, args.repeat)
        floor = baseline(logs, spec, args.repeat)
        rows.append(
            (
                data,
                name,
                samples,
                segments,
                samples / seconds,
                samples * members / seconds,
                seconds / floor,
            )
        )
        result[f"{data}: {name}"] = {
            "samples": samples,
            "segments": segments,
            "seconds": seconds,
            "baseline_s": floor,
        }
    print_table(
        f"segmentation throughput, best of {args.repeat} (samples = clock samples of the log)",
        ["data", "detector", "samples", "segments", "samples/s", "leg-samples/s", "x numpy pass"],
        rows,
    )
    write_json("segment_throughput", result)


if __name__ == "__main__":
    main()
