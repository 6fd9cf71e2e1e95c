"""The label UI's poll at two sizes of label history, in one run.

Ingests the bundled sample into a scratch store, grows its labels table by another
writer's commits (as a second server or `labels add` makes them) to `--small` and then
`--large` events, and at each size times a poll of the queue (`SegmentQueue.refresh_labels`)
after one new single-event commit, against what the poll did before: the whole table read
and resolved. It prints per size the median poll time, the data files and rows the poll read,
and the ratio large/small of each way.

    python bench/label_poll.py [--small 100] [--large 5000] [--polls 7] [--batch 100]

`--batch`: events per commit while growing (1: as the UI commits them; maintenance compacts
the table on its own past 64 small files); the measured commits are single events.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from terrainlog.label_ui import SegmentQueue
from terrainlog.labels.current import resolve
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.store import Store

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", type=int, default=100)
    parser.add_argument("--large", type=int, default=5000)
    parser.add_argument("--polls", type=int, default=7)
    parser.add_argument("--batch", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch) / "store"
        ingest(root)
        store, writer = Store.open(root), Store.open(root)  # the UI's and another writer's
        queue = SegmentQueue.open(store)
        segments = [r.segment_id for r in queue.rows]
        rows = {}
        for size in (args.small, args.large):
            grow(writer, segments, size - read_events(writer).num_rows, args.batch)
            queue.refresh_labels(store)
            rows[size] = measure(store, writer, queue, segments, args.polls)
    print(
        f"{'events':>8} {'table files':>12} {'poll ms':>8} {'read files':>11} {'rows':>5}", end=""
    )
    print(f" {'full read ms':>13}")
    for size, (live, poll, files, read, full) in rows.items():
        print(f"{size:>8} {live:>12} {poll:>8.2f} {files:>11} {read:>5} {full:>13.2f}")
    (_a, p1, *_r, f1), (_b, p2, *_s, f2) = rows[args.small], rows[args.large]
    print(f"ratio {args.large}/{args.small}: poll {p2 / p1:.2f}x, full read {f2 / f1:.2f}x")
    return 0


def ingest(root: Path) -> None:
    sample = REPO / "data" / "sample" / "borealtc"
    argv = [sys.executable, "-m", "terrainlog", "ingest", str(sample), "--profile"]
    argv += ["husky-borealtc", "--store", str(root), "--no-progress"]
    done = subprocess.run(argv, check=False, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"ingest of the sample: exit {done.returncode}: {done.stderr[-800:]}")


def one(segments: list[str], i: int) -> LabelEvent:
    return LabelEvent(segments[i % len(segments)], ("ice", "snow")[i % 2], "bench")


def grow(writer: Store, segments: list[str], count: int, size: int) -> None:
    for start in range(0, max(count, 0), size):
        batch = [one(segments, start + i) for i in range(min(size, count - start))]
        commit_events(writer, batch, "bench: grow")


def measure(
    store: Store, writer: Store, queue: SegmentQueue, segments: list[str], polls: int
) -> tuple[int, float, int, int, float]:
    """(the table's live data files, median poll ms, files and rows its last poll read,
    median full read ms)."""
    poll, full = [], []
    for _ in range(polls):
        commit_events(writer, [one(segments, uuid.uuid4().int % len(segments))], "bench: one")
        started = time.perf_counter()
        queue.refresh_labels(store)
        poll.append(time.perf_counter() - started)
        started = time.perf_counter()
        resolve(store.labels.read(store.labels.version()), "latest")  # the poll before
        full.append(time.perf_counter() - started)
    files, read = queue.labels_read
    live = len(store.labels.added(None).files)
    return live, statistics.median(poll) * 1e3, files, read, statistics.median(full) * 1e3


if __name__ == "__main__":
    raise SystemExit(main())
