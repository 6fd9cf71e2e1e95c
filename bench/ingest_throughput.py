"""Ingest throughput against an I/O floor measured in the same run.

a. The whole BorealTC set (CSV) with the builtin profile husky-borealtc, jobs 1 and 2, into a
   fresh temporary store. Floor: parse every CSV with the fastest reader available
   plus write the normalised output's message bytes with the mcap writer.
b. A generated ROS 2 bag (IMU 400 Hz, 12-joint JointState, 4 WrenchStamped topics) with the
   builtin profile ros2-generic, jobs 1, in a subprocess whose peak RSS is measured. Floor:
   read and deserialise every message with rosbags' AnyReader plus write the normalised
   output's message bytes with the mcap writer.

ratio = ingest seconds / floor seconds, in wall time and in CPU time; the goal is a ratio of
at most 2 (and, for the bag, a peak RSS under 1 GB). The figures are printed, never asserted.

    python bench/ingest_throughput.py                    # both, defaults (~5 min on 2 cores)
    python bench/ingest_throughput.py --bag-gb 0.05      # quick
    python bench/ingest_throughput.py --skip-bag --repeat 1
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
import threading
import time
from pathlib import Path
from typing import Any

from _common import (
    DEFAULT_BOREALTC,
    Timer,
    check_free_space,
    floor_write,
    machine,
    normalised_messages,
    print_table,
    run_ingest,
    write_json,
)

NAME = "ingest_throughput"
INFO_READER = "pandas dtype=str + to_numeric (as terrainlog; info)"


# --------------------------------------------------------------------------- ingest itself


def _status_mb() -> dict[str, float]:
    """VmHWM (peak RSS of this process since exec), VmRSS, RssAnon, RssFile, in MB."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmHWM", "VmRSS", "RssAnon", "RssFile"):
            out[key] = int(value.split()[0]) / 1024  # kB
    return out


class MemoryWatch:
    """Samples this process's anonymous RSS every `period` s; VmHWM gives the overall peak.

    The peak is read from /proc/self/status, not from getrusage: a child's ru_maxrss starts
    from its parent's RSS at fork time, which would charge the benchmark's own memory to it.
    """

    def __init__(self, period: float = 0.02) -> None:
        self.period = period
        self.peak_anon_mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.peak_anon_mb = max(self.peak_anon_mb, _status_mb().get("RssAnon", 0.0))

    def __enter__(self) -> MemoryWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def figures(self) -> dict[str, float]:
        now = _status_mb()
        return {
            "peak_rss_mb": now.get("VmHWM", 0.0),
            "peak_rss_anon_mb": max(self.peak_anon_mb, now.get("RssAnon", 0.0)),
        }


def _import_ingest() -> None:
    """What an ingest imports, loaded before any timing (the floors do not pay for imports)."""
    import deltalake  # noqa: F401

    import terrainlog.ingest.readers
    import terrainlog.ingest.run
    import terrainlog.store  # noqa: F401


def child_ingest(bag: Path, store_root: Path) -> None:
    """Subprocess side of part b: ingest and print the figures as one JSON line."""
    _import_ingest()
    with MemoryWatch() as watch:
        result = run_ingest([bag], "ros2-generic", store_root, jobs=1)
    print("RESULT " + json.dumps({**result, **watch.figures()}))


def child_idle() -> None:
    """Subprocess that imports what an ingest imports and does nothing: the RSS baseline."""
    with MemoryWatch() as watch:
        _import_ingest()
    print("RESULT " + json.dumps(watch.figures()))


def in_subprocess(args: list[str]) -> tuple[dict[str, Any], float]:
    """Run this script with `args`; (its RESULT, wall seconds)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), *args],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    out = proc.stdout.read()
    status = proc.wait()
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"child {args} failed with exit status {status}:\n{out}")
    line = next(x for x in out.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :]), wall


# --------------------------------------------------------------------------- floors
# Each floor returns wall seconds and CPU seconds (this process, all its threads). CPU time
# hardly moves when other work shares the machine, so the CPU ratio is the steadier figure.


def floor_write_objects(objects: list[str], tmp: Path) -> tuple[float, float, int, int]:
    """Write the message bytes of every normalised file again with the mcap writer."""
    timer = Timer()
    count = size = 0
    out = tmp / "floor.mcap"
    for obj in objects:
        n, b = floor_write(out, normalised_messages(Path(obj)), timer)
        count, size = count + n, size + b
    out.unlink(missing_ok=True)
    return timer.seconds, timer.cpu_seconds, count, size


def floor_parse_csv(files: list[Path]) -> dict[str, tuple[float, float]]:
    """(wall, CPU) seconds to parse every CSV into float64 arrays, per reader.

    The floor takes the fastest of the first three; the last one parses the way terrainlog's
    CSV reader does (every column as text, then pd.to_numeric), for comparison only.
    """
    import pandas as pd
    import pyarrow.csv as pacsv

    def arrow(f: Path) -> None:
        for col in pacsv.read_csv(f).columns:
            col.to_numpy()

    def pandas(engine: str) -> Any:
        def parse(f: Path) -> None:
            frame = pd.read_csv(f, engine=engine)
            for name in frame.columns:
                frame[name].to_numpy()

        return parse

    def as_terrainlog(f: Path) -> None:
        frame = pd.read_csv(f, dtype=str, keep_default_na=False, na_values=[""])
        for name in frame.columns:
            pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype="float64")

    readers = {
        "pyarrow.csv": arrow,
        "pandas, pyarrow engine": pandas("pyarrow"),
        "pandas, C engine": pandas("c"),
        INFO_READER: as_terrainlog,
    }
    out: dict[str, tuple[float, float]] = {}
    for name, parse in readers.items():
        timer = Timer()
        with timer:
            for f in files:
                parse(f)
        out[name] = (timer.seconds, timer.cpu_seconds)
    return out


def floor_read_bag(bag: Path) -> tuple[float, float, int, int]:
    """Read and deserialise every message of a bag with AnyReader: wall, CPU, count, bytes."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = size = 0
    timer = Timer()
    with timer, AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        deserialize = reader.deserialize
        for conn, _t, raw in reader.messages():
            deserialize(raw, conn.msgtype)
            count += 1
            size += len(raw)
    return timer.seconds, timer.cpu_seconds, count, size


# --------------------------------------------------------------------------- stage breakdown

# (label, module, attribute; "Class.method" for methods, depth in the printed tree).
# Functions are wrapped where the caller looks them up (run.py imports names directly).
STAGES = [
    ("load_profile (once per log)", "terrainlog.ingest.run", "load_profile", 0),
    ("hash_file (sources, output)", "terrainlog.ingest.run", "hash_file", 0),
    ("copy_and_hash (+ fsync)", "terrainlog.ingest.run", "copy_and_hash", 0),
    ("stage_copy (sources into staging)", "terrainlog.ingest.run", "stage_copy", 0),
    ("read_log", "terrainlog.ingest.run", "read_log", 0),
    ("pd.read_csv as text (_load)", "terrainlog.ingest.readers.csv", "_load", 1),
    ("to_numeric and checks (_numeric)", "terrainlog.ingest.readers.csv", "_numeric", 1),
    ("normalise", "terrainlog.ingest.run", "normalise", 0),
    ("clean (timestamp policy)", "terrainlog.ingest.normalise", "clean", 1),
    ("Resampler.block", "terrainlog.ingest.resample", "Resampler.block", 1),
    ("NormalizedWriter.add_block", "terrainlog.normalized.writer", "NormalizedWriter.add_block", 1),
    ("NormalizedWriter._finish", "terrainlog.normalized.writer", "NormalizedWriter._finish", 1),
    ("waiting for the commit thread", "terrainlog.ingest.run", "_Committer.wait", 0),
    ("Store.commit_logs", "terrainlog.store.store", "Store.commit_logs", 0),
    ("keys of the tables (Table.keys)", "terrainlog.store.tables", "Table.keys", 1),
    ("journal (write_synced)", "terrainlog.store.journal", "write_synced", 1),
    ("syncfs (Store.sync)", "terrainlog.store.store", "Store.sync", 1),
    ("Delta commits (Table.append)", "terrainlog.store.tables", "Table.append", 1),
]
# Stages that run in the ingest's commit thread, beside the others (not part of "other"),
# where the code has one.
THREAD_STAGES = {"Store.commit_logs"}


def thread_stages() -> set[str]:
    import terrainlog.ingest.run

    return THREAD_STAGES if hasattr(terrainlog.ingest.run, "_Committer") else set()


def stage_breakdown(root: Path, store: Path) -> tuple[float, list[tuple[str, int, float, int]]]:
    """One jobs=1 ingest with the STAGES wrapped in timers; (total s, [(label, depth, s, n)]).

    The wrappers cost about a microsecond per call, so this run is not one of the timed ones.
    Stages that the code no longer has are left out.
    """
    import functools
    import importlib

    spent: dict[str, float] = {}
    calls: dict[str, int] = {}
    undo = []
    for label, module_name, attr, _depth in STAGES:
        owner: Any = importlib.import_module(module_name)
        name = attr
        if "." in attr:
            cls, name = attr.split(".")
            owner = getattr(owner, cls, None)
        original = getattr(owner, name, None) if owner is not None else None
        if original is None:
            continue
        spent[label], calls[label] = 0.0, 0

        def timed(*a: Any, _f: Any = original, _l: str = label, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                spent[_l] += time.perf_counter() - t0
                calls[_l] += 1

        setattr(owner, name, functools.wraps(original)(timed))
        undo.append((owner, name, original))
    settle()
    try:
        total = run_ingest([root], "husky-borealtc", store, jobs=1)["seconds"]
    finally:
        for owner, name, original in reversed(undo):
            setattr(owner, name, original)
    rows = [(label, d, spent[label], calls[label]) for label, _m, _a, d in STAGES if label in spent]
    return total, rows


# --------------------------------------------------------------------------- parts


def settle() -> None:
    """Write out what earlier work left dirty, untimed, before a timed run: the files of the
    run before (and the blocks its removed store freed, which this mount discards at the
    next journal commit) would otherwise be paid by the next run's first sync."""
    os.sync()


def part_borealtc(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    root: Path = args.borealtc
    if not root.is_dir():
        print(f"\n(a) skipped: no BorealTC set at {root} (give --borealtc PATH)")
        return {"skipped": f"no BorealTC set at {root}"}
    _import_ingest()
    from terrainlog.ingest import discover
    from terrainlog.profiles import load_profile

    files = sorted(
        p for log in discover([root], load_profile("husky-borealtc")) for p in log.files()
    )
    source_bytes = sum(p.stat().st_size for p in files)
    print(f"(a) BorealTC: {len(files)} CSV files, {source_bytes / 1e6:.1f} MB, from {root}")

    runs: dict[int, list[dict[str, Any]]] = {}
    floors: list[dict[str, Any]] = []
    for rep in range(args.repeat):
        for jobs in args.jobs:
            store = tmp / f"store-{jobs}-{rep}"
            settle()
            r = run_ingest([root], "husky-borealtc", store, jobs)
            print(
                f"  ingest jobs={jobs} run {rep + 1}: {r['seconds']:.2f} s "
                f"(CPU {r['cpu_s']:.2f} s in this process), {r['registered']} logs"
            )
            if len(floors) <= rep:  # the floor once per repeat, between the ingests
                settle()
                parse = floor_parse_csv(files)
                write_s, write_cpu, messages, payload = floor_write_objects(r["objects"], tmp)
                floors.append(
                    {
                        "parse": parse,
                        "write": (write_s, write_cpu),
                        "messages": messages,
                        "payload": payload,
                    }
                )
                best = min(v[0] for k, v in parse.items() if k != INFO_READER)
                print(f"  floor run {rep + 1}: parse {best:.2f} s, write {write_s:.2f} s")
            del r["objects"]
            runs.setdefault(jobs, []).append(r)
            shutil.rmtree(store)

    candidates = [k for k in floors[0]["parse"] if k != INFO_READER]

    def best_parse(k: str, i: int) -> float:
        return min(f["parse"][k][i] for f in floors)

    reader = min(candidates, key=lambda k: best_parse(k, 0))
    parse_s = best_parse(reader, 0)
    parse_cpu = min(best_parse(k, 1) for k in candidates)
    write_s = min(f["write"][0] for f in floors)
    write_cpu = min(f["write"][1] for f in floors)
    floor_s, floor_cpu = parse_s + write_s, parse_cpu + write_cpu
    result: dict[str, Any] = {
        "source": str(root),
        "csv_files": len(files),
        "source_bytes": source_bytes,
        "repeat": args.repeat,
        "floor": {
            "parse_s": parse_s,
            "parse_cpu_s": parse_cpu,
            "parse_reader": reader,
            "parse_by_reader": {
                k: {"seconds": best_parse(k, 0), "cpu_s": best_parse(k, 1)}
                for k in floors[0]["parse"]
            },
            "write_s": write_s,
            "write_cpu_s": write_cpu,
            "write_messages": floors[0]["messages"],
            "write_payload_bytes": floors[0]["payload"],
            "seconds": floor_s,
            "cpu_s": floor_cpu,
        },
        "runs": {},
    }
    rows = []
    for jobs, rs in runs.items():
        best = min(rs, key=lambda r: r["seconds"])
        seconds = best["seconds"]
        cpu = min(r["cpu_s"] for r in rs) if jobs <= 1 else None  # workers: other processes
        entry = {
            **best,
            "seconds_all": [r["seconds"] for r in rs],
            "seconds_median": statistics.median(r["seconds"] for r in rs),
            "cpu_s": cpu,
            "clock_samples_per_s": best["clock_samples"] / seconds,
            "source_samples_per_s": best["source_samples"] / seconds,
            "ratio_to_floor": seconds / floor_s,
            "cpu_ratio_to_floor": cpu / floor_cpu if cpu is not None else None,
        }
        result["runs"][str(jobs)] = entry
        rows.append(
            (
                f"ingest jobs={jobs}",
                best["registered"],
                best["source_samples"],
                entry["source_samples_per_s"],
                entry["clock_samples_per_s"],
                seconds,
                entry["ratio_to_floor"],
                cpu if cpu is not None else "",
                entry["cpu_ratio_to_floor"] or "",
            )
        )
    src = runs[args.jobs[0]][0]
    rows.append(
        (
            f"floor: parse ({reader}) + mcap write",
            src["registered"],
            src["source_samples"],
            src["source_samples"] / floor_s,
            src["clock_samples"] / floor_s,
            floor_s,
            1.0,
            floor_cpu,
            1.0,
        )
    )
    blank = ("", "", "", "")
    rows.append(("  floor: parse", *blank, parse_s, parse_s / floor_s, parse_cpu, ""))
    rows.append(("  floor: mcap write", *blank, write_s, write_s / floor_s, write_cpu, ""))
    for k, v in result["floor"]["parse_by_reader"].items():
        rows.append(
            (f"  parse with {k}", *blank, v["seconds"], v["seconds"] / floor_s, v["cpu_s"], "")
        )
    print_table(
        f"(a) BorealTC, husky-borealtc: best of {args.repeat}; ratio = ingest / floor "
        "(goal <= 2), in wall and in CPU seconds",
        [
            "",
            "runs",
            "source samples",
            "source samples/s",
            "clock samples/s",
            "seconds",
            "ratio",
            "CPU s",
            "CPU ratio",
        ],
        rows,
    )
    print(
        f"  clock samples: {src['clock_samples']:,}; floor writes "
        f"{result['floor']['write_messages']:,} messages, "
        f"{result['floor']['write_payload_bytes'] / 1e6:.1f} MB (the normalised output's bytes)"
    )
    if args.breakdown:
        total, stages = stage_breakdown(root, tmp / "store-breakdown")
        shutil.rmtree(tmp / "store-breakdown")
        threaded = thread_stages()
        top = sum(sec for lb, d, sec, _n in stages if d == 0 and lb not in threaded)
        stages.append(("other (discover, store open, rows, pool)", 0, total - top, 0))
        result["breakdown"] = {
            "seconds": total,
            "stages": [
                {"stage": lb, "depth": d, "seconds": sec, "calls": n} for lb, d, sec, n in stages
            ],
        }
        print_table(
            f"(a) where an ingest's time goes: jobs=1, stages timed, {total:.2f} s in all",
            ["stage", "calls", "seconds", "share"],
            [("  " * d + lb, n, sec, f"{100 * sec / total:.1f}%") for lb, d, sec, n in stages],
        )
        if any(lb in threaded for lb, _d, _s, _n in stages):
            print(
                "  Store.commit_logs runs in the ingest's commit thread, beside the stages "
                "above it; what the reading waited for it is the row before it"
            )
    return result


def part_bag(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    from _genbag import generate

    check_free_space(tmp, int(args.bag_gb * 3.5e9) + (200 << 20))
    bag = tmp / "bag"
    print(f"\n(b) generating a {args.bag_gb} GB ROS 2 bag ({args.storage}) in {bag}")
    info = generate(bag, gb=args.bag_gb, storage=args.storage)
    print(
        f"  {info.bytes / 1e9:.3f} GB on disk, {info.messages:,} messages, "
        f"{info.duration_s:,.0f} s of data, generated in {info.seconds:.1f} s"
    )

    idle, _ = in_subprocess(["--child-idle"])
    idle_rss = idle["peak_rss_mb"]
    store = tmp / "bag-store"
    settle()
    r, wall = in_subprocess(["--child-ingest", str(bag), str(store)])
    rss, seconds, cpu = r["peak_rss_mb"], r["seconds"], r["cpu_s"]
    print(
        f"  ingest: {seconds:.1f} s, CPU {cpu:.1f} s ({wall:.1f} s with interpreter start), "
        f"peak RSS {rss:.0f} MB (anonymous {r['peak_rss_anon_mb']:.0f} MB)"
    )
    if r["failed"]:
        print(f"  FAILED: {r['failed']}")

    settle()
    read_s, read_cpu, read_n, read_bytes = floor_read_bag(bag)
    print(f"  floor read: {read_s:.1f} s, CPU {read_cpu:.1f} s for {read_n:,} messages")
    write_s, write_cpu, w_messages, w_payload = floor_write_objects(r["objects"], tmp)
    print(f"  floor write: {write_s:.1f} s, CPU {write_cpu:.1f} s for {w_payload / 1e6:.1f} MB")
    floor_s, floor_cpu = read_s + write_s, read_cpu + write_cpu
    shutil.rmtree(store)
    if not args.keep:
        shutil.rmtree(bag)

    result = {
        "bag": info.as_json(),
        "ingest": {
            **{k: v for k, v in r.items() if k != "objects"},
            "wall_s": wall,
            "idle_child_peak_rss_mb": idle_rss,
            "messages_per_s": r["source_samples"] / seconds,
            "clock_samples_per_s": r["clock_samples"] / seconds,
            "ratio_to_floor": seconds / floor_s,
            "cpu_ratio_to_floor": cpu / floor_cpu,
        },
        "floor": {
            "read_s": read_s,
            "read_cpu_s": read_cpu,
            "read_messages": read_n,
            "read_payload_bytes": read_bytes,
            "write_s": write_s,
            "write_cpu_s": write_cpu,
            "write_messages": w_messages,
            "write_payload_bytes": w_payload,
            "seconds": floor_s,
            "cpu_s": floor_cpu,
        },
    }
    gb = info.bytes / 1e9
    rows = [
        (
            "ingest jobs=1 (subprocess)",
            gb,
            r["source_samples"],
            r["source_samples"] / seconds,
            r["clock_samples"] / seconds,
            rss,
            seconds,
            seconds / floor_s,
            cpu,
            cpu / floor_cpu,
        ),
        (
            "floor: AnyReader+deserialise + mcap write",
            gb,
            read_n,
            read_n / floor_s,
            r["clock_samples"] / floor_s,
            "",
            floor_s,
            1.0,
            floor_cpu,
            1.0,
        ),
        (
            "  floor: read + deserialise",
            *("", "", read_n / read_s, "", ""),
            read_s,
            read_s / floor_s,
            read_cpu,
            "",
        ),
        ("  floor: mcap write", *("",) * 5, write_s, write_s / floor_s, write_cpu, ""),
        ("idle child (imports only)", *("",) * 4, idle_rss, *("",) * 4),
    ]
    print_table(
        f"(b) ROS 2 bag ({args.storage}), ros2-generic; ratio = ingest / floor (goal <= 2), "
        "peak RSS goal < 1024 MB",
        [
            "",
            "bag GB",
            "messages",
            "messages/s",
            "clock samples/s",
            "peak RSS MB",
            "seconds",
            "ratio",
            "CPU s",
            "CPU ratio",
        ],
        rows,
    )
    print(
        f"  clock samples: {r['clock_samples']:,} at the fastest channel's rate; "
        f"normalised output {r['object_bytes'] / 1e6:.1f} MB on disk"
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC, help="BorealTC folder")
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="(a) jobs to run")
    parser.add_argument("--repeat", type=int, default=3, help="(a) runs per jobs value; best")
    parser.add_argument("--bag-gb", type=float, default=1.0, help="(b) bag size on disk, GB")
    parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap", help="(b)")
    parser.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()), help="scratch")
    parser.add_argument("--keep", action="store_true", help="(b) keep the generated bag")
    parser.add_argument(
        "--no-breakdown",
        dest="breakdown",
        action="store_false",
        help="(a) skip the extra run that times the stages of an ingest",
    )
    parser.add_argument("--skip-borealtc", action="store_true")
    parser.add_argument("--skip-bag", action="store_true")
    parser.add_argument("--child-ingest", nargs=2, type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--child-idle", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_ingest:
        child_ingest(*args.child_ingest)
        return
    if args.child_idle:
        child_idle()
        return

    result: dict[str, Any] = {"machine": machine(), "args": vars(args)}
    with tempfile.TemporaryDirectory(prefix="terrainlog-bench-", dir=args.tmp) as scratch:
        tmp = Path(scratch)
        if not args.skip_borealtc:
            result["borealtc"] = part_borealtc(args, tmp)
        if not args.skip_bag:
            result["bag"] = part_bag(args, tmp)
    write_json(NAME, result)


if __name__ == "__main__":
    main()
