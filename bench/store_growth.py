"""Store growth: what each everyday operation costs as a store fills, at 1x, 10x and 100x.

One store is grown step by step. At size S it holds S x `--logs-per-x` logs made by copying
small runs of the shared BorealTC set under new run numbers (each copy a new log id) plus
ceil(S x `--sims-per-x`) simulated hexapod logs (`terrainlog simulate`), and S x
`--events-per-x` label events appended one event per commit, as the label UI and `labels add`
write them, in day-sized batches (`--day`). At each size it prints the cost of:

- one label append (p50/p95 over the last day's appends; in this process, as a UI server);
- `logs`, `segments --json`, `labels list --counts`, `dataset create`, `store verify --quick`
  and `store verify` (deep), `retrain` with nothing to do, and an ingest of 10 new logs:
  each the CLI in a fresh process, wall time (an interpreter that only imports the CLI is
  the baseline beside them); `store verify --since-last` after 10 more single appends (what
  changed since the deep check, the same at every size);
- `load_dataset` of the version just made, cold (no dataset caches) then warm;
- the label UI: `terrainlog label` started as a server (until it prints its URL) and its RSS
  then; its first segment through the Python API in a fresh process (the queue opened and
  the first segment's window read, as the server does for a new page), not in a browser;
- files and bytes per table (data files, log files).

The last column is the ratio of the largest size to the smallest, in the same run.
`--baseline-tree DIR` also times `--appends` single appends on the bundled sample store
with the terrainlog package found in DIR (for example an older commit:
`git archive REV terrainlog | tar -x -C DIR`) and with this tree, one after the other.
Benchmarks print figures; nothing is asserted.

    python bench/store_growth.py --sizes 1,10 --events-per-x 100     # quick: minutes
    python bench/store_growth.py --sizes 1,10,100                    # the full run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, REPO, machine, print_table, write_json

# Small BorealTC runs (an IMU file and a wheel file each): copied under new run numbers.
RUNS = (
    ("ICE", "11"),
    ("ICE", "04"),
    ("SANDY_LOAM", "00"),
    ("SANDY_LOAM", "09"),
    ("ASPHALT", "02"),
    ("ICE", "07"),
    ("FLOORING", "01"),
    ("SNOW", "04"),
)
# The retrain's recipe selects the first four copies (two runs of two terrains, so each of
# its two run-wise folds trains on both); the label growth never touches their segments.
RETRAIN_LOGS = tuple(f"{RUNS[n][0]}/{n + 1000:05d}" for n in range(4))
TERRAINS = ("asphalt", "snow", "ice", "flooring", "sandy_loam")
RETRAIN = """\
name: growth
dataset:
  name: growth-retrain
  segments: window
  filters: ["name in {{{names}}}"]
  folds: 2
candidates:
  - pipeline: alof-adaboost
promotion:
  metric: accuracy
  margin: 0.01
predict: false
allow_untestable: true
"""
FIRST_SEGMENT = """\
import sys, time
t0 = time.perf_counter()
from terrainlog.label_ui.queue import SegmentQueue
from terrainlog.label_ui.views import LogViews
from terrainlog.store import Store
store = Store.open(sys.argv[1])
t1 = time.perf_counter()
queue = SegmentQueue.open(store, kind="window")
t2 = time.perf_counter()
row = queue.rows[0]
views = LogViews(store)
window = views.window(row.log_id, row.start_index, row.end_index, views.channels(row.log_id), 50)
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, len(queue.rows))
"""
APPENDS = """\
import shutil, sys, time
from pathlib import Path
from terrainlog.labels import LabelEvent, append_events
from terrainlog.store import Store
source, target, block = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
shutil.rmtree(target, ignore_errors=True)
shutil.copytree(source, target)
store = Store.open(target)
ids = sorted(store.segments.keys("segment_id"))
i = 0
print("ready", flush=True)
while sys.stdin.readline().strip() == "go":
    times = []
    for _ in range(block):
        t = time.perf_counter()
        append_events(store, [LabelEvent(ids[(7 * i) % len(ids)], "asphalt", "bench")])
        times.append(time.perf_counter() - t)
        i += 1
    print(" ".join(f"{t:.6f}" for t in times), flush=True)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes", default="1,10,100", help="store sizes, in x (default 1,10,100; none: no growth)"
    )
    parser.add_argument("--logs-per-x", type=int, default=6)
    parser.add_argument("--sims-per-x", type=float, default=0.1)
    parser.add_argument("--events-per-x", type=int, default=200)
    parser.add_argument("--day", type=int, default=100, help="label events per day batch")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each CLI command")
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--tmp", type=Path, default=None)
    parser.add_argument("--baseline-tree", type=Path, default=None)
    parser.add_argument("--appends", type=int, default=1000)
    parser.add_argument("--skip-retrain", action="store_true")
    parser.add_argument(
        "--history-batch",
        type=int,
        default=1,
        help="events per commit of the label history before each size's last day (1: single "
        "commits throughout; 100 with --events-per-x 1000 reaches 10^5 events at 100x)",
    )
    parser.add_argument(
        "--pace",
        type=float,
        default=30.0,
        help="simulated seconds between label commits, for the retention window (0: real)",
    )
    args = parser.parse_args()
    sizes = sorted({int(s) for s in args.sizes.split(",") if s.strip() not in ("", "none")})
    scratch = Path(tempfile.mkdtemp(prefix="store-growth-", dir=args.tmp))
    results: dict[str, Any] = {
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    try:
        if args.baseline_tree is not None:
            results["appends"] = compare_appends(args.baseline_tree, args.appends, scratch)
        results["sizes"] = grow(args, sizes, scratch) if sizes else {}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if sizes:
        report(results, sizes)
    write_json("store_growth", results)
    return 0


# -- the before/after of appends


def compare_appends(tree: Path, count: int, scratch: Path) -> dict[str, Any]:
    """`count` single appends on a copy of the bundled sample store, with the package in
    `tree` and with this tree, one after the other; p50/p95 per block of 100."""
    sample = scratch / "sample"
    run_cli(
        [
            "ingest",
            str(REPO / "data" / "sample" / "borealtc"),
            "--profile",
            "husky-borealtc",
            "--store",
            str(sample),
            "--no-progress",
        ]
    )
    out: dict[str, Any] = {}
    workers = {}
    for name, path in (("baseline", tree), ("this tree", REPO)):
        env = {**os.environ, "PYTHONPATH": str(path)}
        target = scratch / f"appends-{len(workers)}"
        workers[name] = subprocess.Popen(
            [sys.executable, "-c", APPENDS, str(sample), str(target), "100"],
            env=env,
            cwd=scratch,  # not the repository: `python -c` puts the working folder first
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert workers[name].stdout is not None and workers[name].stdout.readline() == "ready\n"
        out[name] = {}
    for done in range(100, count + 1, 100):  # block by block, in turn: the same load for both
        for name, worker in workers.items():
            assert worker.stdin is not None and worker.stdout is not None
            worker.stdin.write("go\n")
            worker.stdin.flush()
            block = sorted(float(t) for t in worker.stdout.readline().split())
            out[name][done] = (pct(block, 50), pct(block, 95))
    for worker in workers.values():
        worker.communicate("stop\n", timeout=60)
    title = (
        f"single appends on the sample store, p50 / p95 ms per 100 (load {os.getloadavg()[0]:.1f})"
    )
    rows = []
    for end in out["baseline"]:
        rows.append(
            [str(end), *(f"{out[n][end][0] * 1e3:.1f} / {out[n][end][1] * 1e3:.1f}" for n in out)]
        )
    print_table(title, ["appends", *out], rows)
    return out


# -- growing the store


def grow(args: argparse.Namespace, sizes: list[int], scratch: Path) -> dict[int, dict[str, Any]]:
    store = scratch / "store"
    made_logs = made_sims = 0
    events = 0
    measured: dict[int, dict[str, Any]] = {}
    retrain_config = None
    sim: Any = None
    for size in sizes:
        t0 = time.perf_counter()
        want_logs, want_sims = size * args.logs_per_x, math.ceil(size * args.sims_per_x)
        batch = scratch / f"logs-{size}"
        copy_runs(args.borealtc, batch, made_logs, want_logs - made_logs)
        if want_logs > made_logs:
            run_cli(
                [
                    "ingest",
                    str(batch),
                    "--profile",
                    "husky-borealtc",
                    "--store",
                    str(store),
                    "--no-progress",
                ]
            )
        made_logs = want_logs
        if want_sims > made_sims:
            sims = scratch / f"sims-{size}"
            for k in range(made_sims, want_sims):
                run_cli(
                    ["simulate", str(sims / f"hex{k:04d}"), "--duration", "20", "--seed", str(k)]
                )
            run_cli(
                [
                    "ingest",
                    str(sims),
                    "--profile",
                    "sim-hexapod",
                    "--store",
                    str(store),
                    "--no-progress",
                ]
            )
            made_sims = want_sims
        shutil.rmtree(batch, ignore_errors=True)
        if retrain_config is None and not args.skip_retrain:
            retrain_config = first_retrain(store, scratch)
        if sim is None and args.pace > 0:
            from append_history import SimClock

            commits = max(sizes) * args.events_per_x // max(1, args.history_batch)
            sim = SimClock(store / "tables" / "labels", args.pace, commits + 20 * args.day)
        grown = time.perf_counter() - t0
        t1 = time.perf_counter()
        appends = add_labels(
            store, size * args.events_per_x - events, args.day, args.history_batch, sim=sim
        )
        events = size * args.events_per_x
        print(
            f"size {size}x: {made_logs} + {made_sims} logs in {grown:.0f} s, "
            f"{events} events in {time.perf_counter() - t1:.0f} s; measuring",
            flush=True,
        )
        measured[size] = measure(args, store, scratch, size, appends, retrain_config)
        measured[size].update({"logs in the store": made_logs + made_sims, "events": events})
    return measured


def copy_runs(borealtc: Path, target: Path, first: int, count: int) -> None:
    """`count` copies of the small runs, numbered from `first`, each under a new run number
    (so a new log id); the terrain stays the folder's name."""
    for n in range(first, first + count):
        terrain, run = RUNS[n % len(RUNS)]
        folder = target / terrain
        folder.mkdir(parents=True, exist_ok=True)
        for kind in ("imu", "pro"):
            source = borealtc / terrain / f"{kind}_{run}.csv"
            if source.exists():
                shutil.copyfile(source, folder / f"{kind}_{n + 1000:05d}.csv")


def first_retrain(store: Path, scratch: Path) -> Path:
    """A retrain config over three logs (whose segments the label growth never touches), run
    once: later runs find nothing to do unless those segments change."""
    config = scratch / "retrain.yaml"
    config.write_text(RETRAIN.format(names=", ".join(RETRAIN_LOGS)))
    run_cli(["retrain", "--config", str(config), "--store", str(store), "--no-progress"])
    return config


_SEGMENTS: list[str] = []


def add_labels(
    root: Path, count: int, day: int, batch: int = 1, *, offset: int = 0, sim: Any = None
) -> list[float]:
    """`count` label events: with `batch` > 1, all but the last `day` in commits of `batch`
    events (a history of many commits without hours of single ones), then single-event
    commits in batches of `day` (a fresh Store per day, as a new server or CLI process would
    open it); the seconds of the last day's appends. `sim` (append_history.SimClock) gives
    each commit its simulated time."""
    from terrainlog.labels import LabelEvent, append_events
    from terrainlog.store import Store

    store = Store.open(root)
    kept = set(RETRAIN_LOGS)
    rows = store.segments_table().to_pylist()
    logs = {r["log_id"]: r["name"] for r in store.logs_table().to_pylist()}
    ids = sorted(
        r["segment_id"] for r in rows if r["kind"] == "window" and logs[r["log_id"]] not in kept
    )
    times: list[float] = []
    done = 0

    def event(n: int) -> LabelEvent:
        n += offset
        return LabelEvent(ids[(7919 * n) % len(ids)], TERRAINS[n % len(TERRAINS)], f"user{n % 3}")

    while batch > 1 and done < count - day:
        events = [event(done + i) for i in range(min(batch, count - day - done))]
        append_events(store, events, description="bench: history")
        done += len(events)
        if sim is not None:
            sim.advance()
    while done < count:
        store = Store.open(root)
        times = []
        for i in range(min(day, count - done)):
            one = event(done + i)
            t = time.perf_counter()
            append_events(store, [one])
            times.append(time.perf_counter() - t)
            if sim is not None:
                sim.advance()  # untimed
        done += len(times)
    return times


# -- measuring one size


def measure(  # noqa: PLR0917
    args: argparse.Namespace,
    store: Path,
    scratch: Path,
    size: int,
    appends: list[float],
    retrain: Path | None,
) -> dict[str, Any]:
    s = ["--store", str(store)]
    out: dict[str, Any] = {}
    if appends:
        ordered = sorted(appends)
        out["append p50"], out["append p95"] = pct(ordered, 50), pct(ordered, 95)
    out["python -c 'import terrainlog.cli'"] = best(
        args.repeat, [sys.executable, "-c", "import terrainlog.cli"]
    )
    out["logs"] = best(args.repeat, cli(["logs", *s]))
    out["segments --json"] = best(args.repeat, cli(["segments", "--json", *s]))
    out["labels list --counts"] = best(args.repeat, cli(["labels", "list", "--counts", *s]))
    name = f"growth-{size}"
    create = ["dataset", "create", name, "--segments", "window", "--filter", "robot == husky-a200"]
    out["dataset create"] = best(1, cli([*create, "--filter", "channels has imu", *s]))
    out["load_dataset cold"], out["load_dataset warm"] = load_times(store, f"{name}@1")
    if retrain is not None:
        out["retrain (nothing to do)"] = best(
            args.repeat, cli(["retrain", "--config", str(retrain), "--no-progress", *s])
        )
    out["store verify --quick"] = best(1, cli(["store", "verify", "--quick", "--no-progress", *s]))
    out["store verify (deep)"] = best(1, cli(["store", "verify", "--no-progress", *s]))
    add_labels(store, 10, 10, 1, offset=10**6 + size)  # what changed since the deep check
    out["store verify --since-last (10 events)"] = best(
        1, cli(["store", "verify", "--since-last", "--no-progress", *s])
    )
    out.update(ui_times(store))
    fresh = scratch / f"fresh-{size}"
    copy_runs(args.borealtc, fresh, 90000 + size * 100, 10)
    out["ingest 10 logs"] = best(
        1, cli(["ingest", str(fresh), "--profile", "husky-borealtc", "--no-progress", *s])
    )
    shutil.rmtree(fresh, ignore_errors=True)
    out["files"] = table_files(store)
    return out


def load_times(store: Path, ref: str) -> tuple[float, float]:
    code = (
        "import sys, time\n"
        "from terrainlog.datasets import load_dataset\n"
        "from terrainlog.store import Store\n"
        "t = time.perf_counter(); load_dataset(Store.open(sys.argv[1]), sys.argv[2]); "
        "print(time.perf_counter() - t)\n"
    )
    for cache in (store / "cache" / "datasets").glob("*"):
        cache.unlink()
    cold = float(run([sys.executable, "-c", code, str(store), ref]).split()[-1])
    warm = float(run([sys.executable, "-c", code, str(store), ref]).split()[-1])
    return cold, warm


def ui_times(store: Path) -> dict[str, float]:
    """The label server's start (until it prints its URL) and RSS; its first segment through
    the Python API in a fresh process."""
    t0 = time.perf_counter()
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "terrainlog",
            "label",
            "--store",
            str(store),
            "--port",
            "0",
            "--segments",
            "window",
            "--no-token",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert server.stdout is not None
        for line in server.stdout:
            if line.startswith("terrainlog label:"):
                break
        started = time.perf_counter() - t0
        time.sleep(1.0)  # the views' prewarm settles
        rss = rss_mb(server.pid)
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
    _opened, queued, first, _rows = (
        float(v) for v in run([sys.executable, "-c", FIRST_SEGMENT, str(store)]).split()
    )
    return {
        "UI server start": started,
        "UI server RSS MB": rss,
        "UI first segment (queue + window)": queued + first,
        "UI first segment: window only": first,
    }


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def table_files(store: Path) -> dict[str, dict[str, int]]:
    found = {}
    for table in sorted((store / "tables").iterdir()):
        from terrainlog.store.damage import scan_table

        data = list(table.glob("*.parquet"))
        log = list((table / "_delta_log").iterdir()) if (table / "_delta_log").is_dir() else []
        found[table.name] = {
            "live data files": len(scan_table(table).live),
            "data files": len(data),
            "data bytes": sum(p.stat().st_size for p in data),
            "log files": len(log),
            "log bytes": sum(p.stat().st_size for p in log),
        }
    return found


# -- helpers


def cli(argv: list[str]) -> list[str]:
    return [sys.executable, "-m", "terrainlog", *argv]


def run_cli(argv: list[str]) -> str:
    return run(cli(argv))


def run(argv: list[str]) -> str:
    done = subprocess.run(argv, check=False, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv[:6])}...: exit {done.returncode}: {done.stderr[-800:]}")
    return done.stdout


def best(repeat: int, argv: list[str]) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True, check=False)
        times.append(time.perf_counter() - t)
        if done.returncode != 0:
            print(f"  {' '.join(argv[2:5])}: exit {done.returncode}: {done.stderr.strip()[-300:]}")
    return min(times)


def json_lines(text: str) -> list[dict[str, Any]]:
    text = text.strip()
    if text.startswith("["):
        return list(json.loads(text))
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def pct(ordered: list[float], q: float) -> float:
    if not ordered:
        return float("nan")
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def report(results: dict[str, Any], sizes: list[int]) -> None:
    measured = results["sizes"]
    first, last = sizes[0], sizes[-1]
    names = [k for k in measured[first] if k not in ("files", "logs in the store", "events")]
    header = ["", *(f"{s}x" for s in sizes), f"{last}x/{first}x"]
    rows = [
        ["logs in the store", *(str(measured[s]["logs in the store"]) for s in sizes), ""],
        ["label events", *(str(measured[s]["events"]) for s in sizes), ""],
    ]
    for name in names:
        values = [measured[s].get(name, float("nan")) for s in sizes]
        unit = "" if "MB" in name else " s"
        shown = [
            f"{v * 1e3:.1f} ms" if name.startswith("append") else f"{v:.2f}{unit}" for v in values
        ]
        rows.append([name, *shown, f"{values[-1] / values[0]:.2f}" if values[0] else "-"])
    for table in measured[last]["files"]:
        for what in ("live data files", "data files", "log files", "data bytes"):
            values = [measured[s]["files"].get(table, {}).get(what, 0) for s in sizes]
            rows.append(
                [
                    f"{table}: {what}",
                    *(str(v) for v in values),
                    f"{values[-1] / values[0]:.2f}" if values[0] else "-",
                ]
            )
    title = (
        f"store growth (load average {os.getloadavg()[0]:.1f}; CLI figures are wall time of "
        "a fresh process, the import baseline beside them)"
    )
    print_table(title, header, rows)
    _ = statistics  # figures only; no timing is asserted


if __name__ == "__main__":
    raise SystemExit(main())
