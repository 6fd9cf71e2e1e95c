"""Label append history: one label append's cost with 10^3, 10^4 and 10^5 events behind it.

Issue 23's goal: a label append's p95 at 10^5 events within 1.5x of its p95 at 10^3, and
under 50 ms on a quiet machine. `store_growth.py` grows its history one event per commit and
so stops near 2 x 10^4 events; this bench reaches 10^5 in under a minute.

It starts from a store made by ingesting the bundled sample (`terrainlog ingest
data/sample/borealtc --profile husky-borealtc`, a fresh CLI process), then grows the labels
table's history to each of `--sizes` events (default 1000,10000,100000, counting the source
labels the ingest wrote). The growth is made of commits of `--batch` events each (default
100: human label events over the store's window segments, terrains of the taxonomy, three
authors, each commit one `append_events` call). That models a lab's history of many commits
(10^3 commits for 10^5 events at the default) without spending hours on 10^5 single-event
commits: the table's history is many commits, though 100x fewer commit files than 10^5
single-event commits would leave (the live data files are bounded by compaction either way;
`--batch 10` gives 10^4 commits). The store's automatic maintenance is on, as in production
(`store.maintenance.maintain_if_due` after every label commit: small files compacted, a
checkpoint written; its settings, from the environment, are in the JSON).

At each size, a fresh `Store` is opened (as a label server started on that store) and
`--appends` single-event appends are timed in this process, one event per commit, as
`terrainlog labels add` writes them (`append_events` with one event: checks, commit,
maintenance when due; the label UI commits the same way after the same checks). Printed per
size: p50, p95 and max of those appends, the labels table's live data files and commits
(the table version + 1) before them, the load average, and then p95 at the largest size over
p95 at the smallest, side by side in one run. Benchmarks print figures; nothing is asserted.

    python bench/append_history.py                                # ~20 s on 2 idle cores
    python bench/append_history.py --sizes 1000,10000 --appends 100  # quick
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import REPO, machine, print_table, write_json

TERRAINS = ("asphalt", "snow", "ice", "flooring", "sandy_loam")
AUTHORS = ("ana", "bob", "chen")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000", help="label events in history")
    parser.add_argument("--batch", type=int, default=100, help="events per growth commit")
    parser.add_argument("--appends", type=int, default=200, help="timed single appends")
    parser.add_argument(
        "--pace",
        type=float,
        default=30.0,
        help="simulated seconds between commits, for the retention window (0: real time)",
    )
    parser.add_argument("--tmp", type=Path, default=None)
    args = parser.parse_args()
    sizes = sorted({int(s) for s in args.sizes.split(",") if s.strip()})
    scratch = Path(tempfile.mkdtemp(prefix="append-history-", dir=args.tmp))
    results: dict[str, Any] = {
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    try:
        from dataclasses import asdict

        from terrainlog.store.maintenance import Settings

        results["maintenance"] = asdict(Settings.from_env())
        results["sizes"] = grow_and_time(args, sizes, scratch / "store")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    report(results["sizes"], sizes, results["maintenance"])
    write_json("append_history", results)
    return 0


def grow_and_time(args: argparse.Namespace, sizes: list[int], root: Path) -> dict[int, Any]:
    from terrainlog.labels import LabelEvent, append_events
    from terrainlog.store import Store

    ingest(root)
    store = Store.open(root)
    ids = sorted(
        r["segment_id"] for r in store.segments_table().to_pylist() if r["kind"] == "window"
    )
    events = store.labels.read().num_rows if store.labels.exists() else 0
    print(f"sample store: {len(ids)} window segments, {events} label events", flush=True)
    n = 0  # events made by this bench, for the segment, terrain and author of the next one

    def event() -> LabelEvent:
        nonlocal n
        made = LabelEvent(
            ids[(7919 * n) % len(ids)], TERRAINS[n % len(TERRAINS)], AUTHORS[n % len(AUTHORS)]
        )
        n += 1
        return made

    estimate = max(sizes) // max(1, args.batch) + len(sizes) * args.appends
    sim = SimClock(store.labels.path, args.pace, estimate) if args.pace > 0 else None
    measured: dict[int, Any] = {}
    for size in sizes:
        t0 = time.perf_counter()
        commits = 0
        while events < size:
            batch = [event() for _ in range(min(args.batch, size - events))]
            append_events(store, batch, description="bench: history")
            events += len(batch)
            commits += 1
            if sim is not None:
                sim.advance()
        grown = time.perf_counter() - t0
        server = Store.open(root)  # as a label server started on the store now
        before = table_state(server)
        disk_before = disk_files(server.labels.path)
        load_before = os.getloadavg()[0]
        times = []
        for _ in range(args.appends):
            one = [event()]
            t = time.perf_counter()
            append_events(server, one, description="labels add")
            times.append(time.perf_counter() - t)
            if sim is not None:
                sim.advance()  # untimed
        events += args.appends
        ordered = sorted(times)
        measured[size] = {
            "events before": size,
            "growth commits": commits,
            "growth seconds": grown,
            "p50 s": pct(ordered, 50),
            "p95 s": pct(ordered, 95),
            "max s": ordered[-1],
            "first s": times[0],
            "live data files": before[0],
            "commits": before[1],
            "live data files after": table_state(server)[0],
            "disk files before": disk_before,
            "disk files after": disk_files(server.labels.path),
            "load average": (load_before, os.getloadavg()[0]),
            "times s": times,
        }
        print(
            f"{size} events: grown in {grown:.0f} s ({commits} commits), "
            f"{args.appends} appends p50 {ordered[len(ordered) // 2] * 1e3:.1f} ms, "
            f"load {load_before:.1f}",
            flush=True,
        )
    return measured


class SimClock:
    """Simulated wall time for the history: each commit `pace` seconds after the one before.
    The commit and checkpoint files a commit made get its simulated time as their
    modification time, and the store's retention window (`store.expiry.clock`) reads this
    clock, so that a history made in minutes expires as one made over days would. It starts
    far enough in the past that it never passes real time (a file not yet given its
    simulated time then looks young, as it is)."""

    def __init__(self, table: Path, pace: float, commits: int) -> None:
        from terrainlog.store import expiry

        self.table, self.pace = table, pace
        self.now = time.time() - 3 * max(1, commits) * pace - 3600
        self.seen = -1
        expiry.clock = lambda: self.now

    def advance(self) -> None:
        from terrainlog.store.damage import commit_file, probe_newest

        start = self.seen if self.seen >= 0 and commit_file(self.table, self.seen).is_file() else 0
        newest = probe_newest(self.table, start)
        for version in range(self.seen + 1, newest + 1):
            self.now += self.pace
            log = self.table / "_delta_log"
            for name in (f"{version:020d}.json", f"{version:020d}.checkpoint.parquet"):
                try:
                    os.utime(log / name, (self.now, self.now))
                except FileNotFoundError:
                    continue  # expired already, or no checkpoint at that version
        self.seen = max(self.seen, newest)


def disk_files(table: Path) -> tuple[int, int]:
    """(data files, log files) of a table on disk."""
    data = sum(1 for p in table.glob("*.parquet"))
    log = sum(1 for p in (table / "_delta_log").iterdir() if p.name[:1].isdigit())
    return data, log


def ingest(root: Path) -> None:
    argv = [
        sys.executable,
        "-m",
        "terrainlog",
        "ingest",
        str(REPO / "data" / "sample" / "borealtc"),
        "--profile",
        "husky-borealtc",
        "--store",
        str(root),
        "--no-progress",
    ]
    done = subprocess.run(argv, check=False, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"ingest of the sample: exit {done.returncode}: {done.stderr[-800:]}")


def table_state(store: Any) -> tuple[int, int]:
    """The labels table's live data files (a damage scan) and commits (version + 1)."""
    from terrainlog.store.damage import scan_table

    version = store.labels.version()
    return len(scan_table(store.labels.path).live), (version or 0) + 1


def pct(ordered: list[float], q: float) -> float:
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def report(measured: dict[int, Any], sizes: list[int], settings: dict[str, Any]) -> None:
    first, last = sizes[0], sizes[-1]
    header = ["", *(f"{s:,} events" for s in sizes), f"{last:,}/{first:,}"]

    def ms(key: str) -> list[str]:
        values = [measured[s][key] for s in sizes]
        return [*(f"{v * 1e3:.1f} ms" for v in values), f"{values[-1] / values[0]:.2f}"]

    def plain(key: str) -> list[str]:
        values = [measured[s][key] for s in sizes]
        return [*(f"{v:,}" for v in values), ""]

    rows = [
        ["append p50", *ms("p50 s")],
        ["append p95", *ms("p95 s")],
        ["append max", *ms("max s")],
        ["first append (fresh Store)", *ms("first s")],
        ["labels: live data files", *plain("live data files")],
        ["labels: commits", *plain("commits")],
        [
            "labels on disk: data / log files, before",
            *(
                f"{measured[s]['disk files before'][0]} / {measured[s]['disk files before'][1]}"
                for s in sizes
            ),
            "",
        ],
        [
            "labels on disk: data / log files, after",
            *(
                f"{measured[s]['disk files after'][0]} / {measured[s]['disk files after'][1]}"
                for s in sizes
            ),
            "",
        ],
        ["growth commits (batches)", *plain("growth commits")],
        [
            "load average (before / after)",
            *(
                f"{measured[s]['load average'][0]:.1f} / {measured[s]['load average'][1]:.1f}"
                for s in sizes
            ),
            "",
        ],
    ]
    title = (
        f"label append with history (single-event commits, {len(measured[first]['times s'])} "
        f"per size; maintenance compact_at {settings['compact_at']})"
    )
    print_table(title, header, rows)
    ratio = measured[last]["p95 s"] / measured[first]["p95 s"]
    print(f"\n  p95({last:,}) / p95({first:,}) = {ratio:.2f}  (goal: at most 1.5, p95 < 50 ms)")


if __name__ == "__main__":
    raise SystemExit(main())
