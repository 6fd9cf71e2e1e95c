"""`terrainlog simulate`: a SYNTHETIC legged-robot log as a real ROS 2 bag."""

from __future__ import annotations

import argparse
from pathlib import Path

from terrainlog.cli.common import Subcommands, add_command, print_json
from terrainlog.simulate.gait import ROBOTS

__all__ = ["register"]

STORAGES = ("mcap", "sqlite3")


def register(commands: Subcommands) -> None:
    sim = add_command(commands, _simulate, json="print the files written as JSON")
    sim.add_argument("out", type=Path, help="output folder")
    sim.add_argument("--robot", choices=list(ROBOTS), default="hexapod")
    sim.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    sim.add_argument("--rate", type=float, default=200.0, help="sensor rate in Hz")
    sim.add_argument("--gait-hz", type=float, help="gait cycles per second")
    sim.add_argument("--duty", type=float, help="share of a cycle a foot stands")
    sim.add_argument("--terrains", help="comma-separated terrain order (asphalt,ice,gravel,…)")
    sim.add_argument("--patch-m", type=float, default=3.0, help="terrain patch length in m")
    sim.add_argument("--noise", type=float, default=1.0, help="noise scale; 0: exact signals")
    sim.add_argument("--speed", type=float, help="walking speed in m/s (default: the robot's)")
    sim.add_argument("--mass", type=float, help="body mass in kg (default: the robot's)")
    sim.add_argument(
        "--gain",
        action="append",
        default=[],
        metavar="GROUP=VALUE",
        help="a sensor group's gain (imu, leg_accel, taxels, wrench, joints; repeatable): "
        "its readings times VALUE, as a robot calibrated otherwise (default 1)",
    )
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--storage", choices=STORAGES, default="mcap")
    sim.add_argument(
        "--no-source-labels",
        action="store_true",
        help="leave out the /terrain topic (segments then ingest unlabelled)",
    )


def _gains(entries: list[str]) -> dict[str, float] | None:
    """--gain GROUP=VALUE entries as {group: gain}; a malformed entry is a SimulationError."""
    from terrainlog.errors import SimulationError

    out: dict[str, float] = {}
    for entry in entries:
        group, sep, value = entry.partition("=")
        try:
            out[group.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise SimulationError(f"--gain {entry!r}: expected GROUP=NUMBER, such as taxels=1.2")
    return out or None


def _simulate(args: argparse.Namespace) -> int:
    """write a SYNTHETIC legged-robot log (a real ROS 2 bag) with its ground truth

    Write a synthetic hexapod or quadruped log as a ROS 2 bag, with the true stance phases
    and terrain of every sample beside it (<name>.truth.parquet, <name>.stances.parquet). The
    bag carries the terrain under the body too (/terrain, std_msgs/String per sample), which
    the profiles ingest as source labels: every segment gets its terrain and purity. For
    tests and demos: no accuracy claim rests on it alone. Ingest it with --profile
    sim-hexapod or sim-quadruped.
    """
    from terrainlog.simulate import simulate

    log = simulate(
        args.out,
        robot=args.robot,
        duration_s=args.duration,
        rate_hz=args.rate,
        gait_hz=args.gait_hz,
        duty=args.duty,
        patch_m=args.patch_m,
        noise=args.noise,
        seed=args.seed,
        storage=args.storage,
        terrains=args.terrains.split(",") if args.terrains else None,
        source_labels=not args.no_source_labels,
        speed_mps=args.speed,
        mass_kg=args.mass,
        gains=_gains(args.gain),
    )
    if args.json:
        print_json(
            {
                "robot": args.robot,
                "bag": str(log.bag),
                "truth": str(log.truth),
                "stances": str(log.stances),
                "profile": log.profile,
            }
        )
        return 0
    print(f"SYNTHETIC {args.robot} log: {log.bag}")
    print(f"truth: {', '.join(str(p) for p in (log.truth, log.stances))}")
    print(f"ingest with: terrainlog ingest {log.bag} --profile {log.profile}")
    return 0
