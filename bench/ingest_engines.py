"""Ingest on the local engine against Ray on this machine (issue 17: Ray as the engine).

N copies of the BorealTC set (72 runs each; every copy's files renamed, `imu_02.csv` of copy
3 becoming `imu_0302.csv`, so each copy is a set of distinct logs) are ingested with the
builtin profile `husky-borealtc` into a fresh store per engine and round:

* `local`: the CLI's default, `choose_jobs` (in-process on two cores or fewer);
* `local-pool`: a local fork-server pool of `--cpus` processes;
* `ray`: one Ray task per log on a local Ray instance of `--cpus` CPUs (started once, its
  start time reported apart), the staged files sent back to the driver as bytes.

Each round runs every engine in turn; printed per engine: seconds, logs/s, source MB/s,
log-hours per second, and the ratio to `local` of the same round; then where the time went:
the driver's commit seconds per batch of 32 logs, the bytes tasks sent back and the driver's
seconds writing them, and the tasks' own seconds per log-hour of data (what one core spends
per hour of robot log); and what a Ray task costs by itself (200 tasks that do nothing).
Every engine's store must hold the same log ids. Figures are printed with the load average,
never asserted.

    python bench/ingest_engines.py [--borealtc PATH] [--copies 2] [--rounds 3] [--cpus 2]

About four minutes on two cores with the defaults (144 logs, three engines, three rounds).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, write_json

NAME = "ingest_engines"
PROFILE = "husky-borealtc"
RUN_FILE = re.compile(r"^(imu|pro)_(\d+)\.csv$")


def make_copies(borealtc: Path, out: Path, copies: int) -> tuple[Path, int]:
    """`copies` renamed copies of the set's CSV runs under `out` (hard links where the
    filesystem allows); returns the folder and its source bytes."""
    total = 0
    for copy in range(copies):
        for path in sorted(borealtc.glob("*/*.csv")):
            match = RUN_FILE.match(path.name)
            if match is None:
                continue
            target = out / path.parent.name / f"{match[1]}_{copy:02d}{match[2]}.csv"
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(path, target)
            except OSError:
                shutil.copyfile(path, target)
            total += path.stat().st_size
    return out, total


def run_engine(name: str, engine: Any, sources: Path, root: Path) -> dict[str, Any]:
    """Ingest `sources` into a new store at `root` on `engine`; the figures of the run."""
    from terrainlog.ingest import discover, ingest
    from terrainlog.ingest.run import IngestStats
    from terrainlog.profiles import load_profile
    from terrainlog.store import Store

    profile = load_profile(PROFILE)
    logs = discover([sources], profile)
    store = Store.open(root, create=True)
    stats = IngestStats()
    load = os.getloadavg()[0]
    started = time.perf_counter()
    outcomes = ingest(store, logs, profile, engine=engine, stats=stats)
    seconds = time.perf_counter() - started
    return {
        "engine": name,
        "seconds": seconds,
        "load_1min_before": load,
        "logs": len(logs),
        "failed": [o.error for o in outcomes if o.status == "failed"],
        "log_ids": sorted(store.log_ids()),
        "log_hours": sum(o.duration_s for o in outcomes) / 3600,
        "task_seconds": sum(o.seconds for o in outcomes),
        "commit_seconds": stats.commit_seconds,
        "commit_logs": stats.commit_logs,
        "bytes_received": stats.bytes_received,
        "unpack_seconds": stats.unpack_seconds,
        "object_bytes": sum(
            r["object_bytes"] + sum(f["bytes"] for f in r["source_files"])
            for r in store.logs_table().to_pylist()
        ),
    }


def make_engines(names: list[str], cpus: int, sources: Path) -> tuple[dict[str, Any], float]:
    """The engines by name, and the seconds the Ray instance took to start (0 without)."""
    from terrainlog.engine import LocalEngine
    from terrainlog.ingest import discover
    from terrainlog.ingest.run import choose_jobs
    from terrainlog.profiles import load_profile

    engines: dict[str, Any] = {}
    ray_start = 0.0
    for name in names:
        if name == "local":
            engines[name] = LocalEngine(choose_jobs(discover([sources], load_profile(PROFILE))))
        elif name == "local-pool":
            engines[name] = LocalEngine(cpus)
        else:
            from terrainlog.engine.ray_engine import RayEngine

            started = time.perf_counter()
            engines[name] = RayEngine(num_cpus=cpus)
            ray_start = time.perf_counter() - started
    return engines, ray_start


def _noop(item: int) -> int:
    return item


def task_overhead(engine: Any, tasks: int = 200) -> float:
    """Milliseconds per task of `tasks` tasks that do nothing (submit, schedule, return)."""
    list(engine.map(_noop, list(range(10))))  # workers up
    started = time.perf_counter()
    list(engine.map(_noop, list(range(tasks))))
    return (time.perf_counter() - started) / tasks * 1000


def summarise(runs: list[dict[str, Any]], source_bytes: int, names: list[str]) -> None:
    """Print the per-engine table (best round counts) and where the time went."""
    base = {r["round"]: r["seconds"] for r in runs if r["engine"] == "local"}
    rows, detail = [], []
    for name in names:
        mine = [r for r in runs if r["engine"] == name]
        best = min(mine, key=lambda r: r["seconds"])
        ratios = [r["seconds"] / base[r["round"]] for r in mine if r["round"] in base]
        rows.append(
            (
                name,
                best["seconds"],
                statistics.median(r["seconds"] for r in mine),
                best["logs"] / best["seconds"],
                source_bytes / 1e6 / best["seconds"],
                best["log_hours"] / best["seconds"] * 3600,
                statistics.median(ratios) if ratios else float("nan"),
                best["load_1min_before"],
            )
        )
        commits = [s for r in mine for s in r["commit_seconds"]]
        detail.append(
            (
                name,
                statistics.median(commits),
                max(commits),
                len(commits) / len(mine),
                best["bytes_received"] / 1e6,
                best["unpack_seconds"],
                best["task_seconds"] / best["log_hours"],
                best["object_bytes"] / 1e6 / best["log_hours"],
            )
        )
    print_table(
        "ingest by engine (best of the rounds; ratio: median of seconds / local's in its round)",
        ["engine", "best s", "median s", "logs/s", "src MB/s", "log-h/h", "ratio", "load"],
        rows,
    )
    print_table(
        "where the time went (best round)",
        [
            "engine",
            "commit s/batch",
            "max",
            "batches",
            "MB back",
            "unpack s",
            "task s/log-h",
            "store MB/log-h",
        ],
        detail,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--copies", type=int, default=2, help="copies of the set (72 logs each)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--cpus", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--engines", nargs="+", default=["local", "local-pool", "ray"])
    args = parser.parse_args()
    if not args.borealtc.is_dir():
        raise SystemExit(f"{args.borealtc}: no BorealTC set (give --borealtc PATH)")
    with tempfile.TemporaryDirectory(prefix="terrainlog-bench-engines-") as scratch:
        sources, source_bytes = make_copies(args.borealtc, Path(scratch) / "src", args.copies)
        logs = len(list(sources.glob("*/pro_*.csv")))
        engines, ray_start = make_engines(args.engines, args.cpus, sources)
        print(f"{logs} logs, {source_bytes / 1e6:.1f} MB of sources, {args.cpus} CPUs")
        overhead = task_overhead(engines["ray"]) if "ray" in engines else float("nan")
        if ray_start:
            print(f"Ray instance started in {ray_start:.1f} s (not in the figures)")
            print(f"Ray task overhead: {overhead:.2f} ms per no-op task")
        runs = []
        for number in range(args.rounds):
            for name, engine in engines.items():
                root = Path(scratch) / f"store-{name}-{number}"
                run = run_engine(name, engine, sources, root) | {"round": number}
                shutil.rmtree(root)
                print(
                    f"round {number} {name}: {run['seconds']:.1f} s "
                    f"(load {os.getloadavg()[0]:.2f})",
                    flush=True,
                )
                runs.append(run)
        for engine in engines.values():
            engine.close()
    ids = {tuple(r["log_ids"]) for r in runs}
    if len(ids) != 1 or any(r["failed"] for r in runs):
        raise SystemExit("the engines' stores differ or logs failed: see the JSON")
    summarise(runs, source_bytes, args.engines)
    print(f"\nload average now: {os.getloadavg()}")
    for run in runs:
        run["log_ids"] = len(run["log_ids"])
    write_json(
        NAME,
        {
            "machine": machine(),
            "copies": args.copies,
            "cpus": args.cpus,
            "logs": logs,
            "source_bytes": source_bytes,
            "ray_start_seconds": ray_start,
            "ray_noop_task_ms": overhead,
            "runs": runs,
        },
    )


if __name__ == "__main__":
    main()
