"""Ingest time and peak memory against the length of a log (issue 12: memory flat in size).

One BorealTC run (the one with the most rows, IMU and wheels) is repeated 1x, 4x, 16x and 64x
into one longer run (times shifted so that the copies follow each other), and each is
ingested with the builtin profile husky-borealtc, jobs 1, into a fresh store, in a fresh
subprocess whose peak RSS (VmHWM) is read from /proc. The baseline of every row is the 1x
log of the same round; a subprocess that only imports what an ingest imports gives the RSS
floor. Goal: seconds per million rows about constant (linear time) and the 64x peak RSS within
1.25x of the 1x one. The peak anonymous RSS (sampled every 20 ms) is printed beside it: it
leaves out mapped library pages, the same at every size. Every round runs the four sizes in
turn; the best time and the median peaks over the rounds count. Figures are printed with the
load average, never asserted.

    python bench/ingest_scaling.py [--borealtc PATH] [--rounds 3] [--sizes 1 4 16 64]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, run_ingest, write_json
from ingest_throughput import MemoryWatch, _import_ingest

NAME = "ingest_scaling"


def _rows(path: Path) -> tuple[str, list[str]]:
    header, *rows = path.read_text().splitlines()
    return header, [r for r in rows if r.strip()]


def pick_run(borealtc: Path) -> tuple[Path, Path]:
    """(imu, pro) of the run with the most rows."""
    best: tuple[int, Path, Path] | None = None
    for imu in sorted(borealtc.glob("*/imu_*.csv")):
        pro = imu.with_name(imu.name.replace("imu_", "pro_"))
        if pro.is_file():
            n = sum(1 for _ in imu.open()) + sum(1 for _ in pro.open())
            if best is None or n > best[0]:
                best = (n, imu, pro)
    if best is None:
        raise SystemExit(f"{borealtc}: no run with an imu_ and a pro_ file")
    return best[1], best[2]


def repeated(source: Path, times: int, out: Path, period_s: float) -> int:
    """Write `source` `times` over, each copy's times shifted past the one before."""
    header, rows = _rows(source)
    cells = [r.split(",", 1) for r in rows]
    t = [float(c[0]) for c in cells]
    shift = t[-1] - t[0] + period_s
    with out.open("w") as f:
        f.write(header + "\n")
        for k in range(times):
            offset = k * shift
            f.writelines(
                f"{t0 + offset!r},{rest}\n" for t0, (_, rest) in zip(t, cells, strict=True)
            )
    return len(rows) * times


def make_logs(imu: Path, pro: Path, sizes: list[int], tmp: Path) -> dict[int, tuple[Path, int]]:
    logs = {}
    for k in sizes:
        folder = tmp / f"x{k}" / imu.parent.name
        folder.mkdir(parents=True)
        rows = repeated(imu, k, folder / "imu_00.csv", 0.01)
        rows += repeated(pro, k, folder / "pro_00.csv", 0.01)
        logs[k] = (folder, rows)
    return logs


def in_subprocess(args: list[str]) -> tuple[dict[str, Any], float]:
    """Run this script with `args` in a fresh interpreter; (its RESULT, wall seconds)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), *args],
        stdout=subprocess.PIPE,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"child {args} failed with exit status {proc.returncode}:\n{proc.stdout}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :]), time.perf_counter() - t0


def child(folder: Path, store: Path) -> None:
    _import_ingest()
    with MemoryWatch() as watch:
        result = run_ingest([folder], "husky-borealtc", store, jobs=1)
    result.pop("objects", None)
    print("RESULT " + json.dumps({**result, **watch.figures()}))


def child_idle() -> None:
    with MemoryWatch() as watch:
        _import_ingest()
    print("RESULT " + json.dumps(watch.figures()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC, help="BorealTC folder")
    parser.add_argument("--rounds", type=int, default=3, help="rounds over all sizes")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 16, 64])
    parser.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()))
    parser.add_argument("--child", nargs=2, type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--child-idle", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(*args.child)
    if args.child_idle:
        return child_idle()
    sizes = sorted(set(args.sizes) | {1})
    tmp = Path(tempfile.mkdtemp(prefix="tl-scaling-", dir=args.tmp))
    try:
        imu, pro = pick_run(args.borealtc)
        logs = make_logs(imu, pro, sizes, tmp)
        runs: dict[int, list[dict[str, Any]]] = {k: [] for k in sizes}
        idle = []
        loads = []
        for r in range(args.rounds):
            idle.append(in_subprocess(["--child-idle"])[0]["peak_rss_mb"])
            for k in sizes:
                store = tmp / f"store-{k}-{r}"
                result, wall = in_subprocess(["--child", str(logs[k][0]), str(store)])
                if result["failed"] or result["registered"] != 1:
                    raise SystemExit(f"{k}x: ingest failed: {result['failed']}")
                runs[k].append({**result, "wall_with_start_s": wall, "load": os.getloadavg()[0]})
                shutil.rmtree(store, ignore_errors=True)
                loads.append(os.getloadavg()[0])
        base_t = min(x["seconds"] for x in runs[1]) / logs[1][1] * 1e6
        base_m = statistics.median(x["peak_rss_mb"] for x in runs[1])
        base_a = statistics.median(x["peak_rss_anon_mb"] for x in runs[1])
        table = []
        for k in sizes:
            per_m = min(x["seconds"] for x in runs[k]) / logs[k][1] * 1e6
            peak = statistics.median(x["peak_rss_mb"] for x in runs[k])
            anon = statistics.median(x["peak_rss_anon_mb"] for x in runs[k])
            load = statistics.median(x["load"] for x in runs[k])
            table.append(
                [
                    f"{k}x",
                    logs[k][1],
                    per_m,
                    per_m / base_t,
                    peak,
                    peak / base_m,
                    anon,
                    anon / base_a,
                    load,
                ]
            )
        print(f"run {imu.parent.name}/{imu.name} + {pro.name}; {args.rounds} rounds")
        print(f"RSS floor (imports only): {statistics.median(idle):.0f} MB")
        print_table(
            "ingest scaling (jobs 1; ratios against the 1x log of the same run)",
            [
                "log",
                "rows",
                "s/M rows",
                "x 1x",
                "peak RSS MB",
                "x 1x",
                "peak anon MB",
                "x 1x",
                "load avg",
            ],
            table,
        )
        write_json(
            NAME,
            {
                "machine": machine(),
                "run": [str(imu), str(pro)],
                "rows": {k: logs[k][1] for k in sizes},
                "runs": runs,
                "idle_vmhwm_mb": idle,
                "table": table,
            },
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return None


if __name__ == "__main__":
    sys.exit(main())
