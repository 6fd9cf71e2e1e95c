"""Labelling UI: server-side time to switch segments and to open a large store.

Simulates a long hexapod log (default 30 min at 200 Hz: about 10,800 contact segments, plus
10 s windows), ingests it, then:

1. opens the store's contact queue (10,000+ segments) as `terrainlog label` does:
   `SegmentQueue.open` + `LogViews` + the first ordering, against the baseline of reading
   the segments table alone;
2. starts the UI in this process, connects Debian's chromium, and times `ClientView.step`
   (next segment: windowed read, plot data, path markers, messages queued to the browser)
   over 10 s windows with the IMU's 10 fields at 200 Hz plotted, against the baseline a
   whole-file tool pays: reading the whole log (`NormalizedLog.read_all`).

Goals: next segment under 200 ms, opening under 5 s. Nothing is asserted.

    python bench/label_ui.py [--minutes 30] [--steps 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _common import REPO, best_of, machine, print_table, write_json

sys.path.insert(0, str(REPO / "web"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()

    from harness import browser, free_port, open_ui

    from terrainlog.cli import main as cli
    from terrainlog.label_ui.app import LabelApp, wait_for_clients
    from terrainlog.label_ui.queue import QueueFilter, SegmentQueue
    from terrainlog.label_ui.session import LabelSession
    from terrainlog.label_ui.views import LogViews
    from terrainlog.normalized import NormalizedLog
    from terrainlog.simulate import simulate
    from terrainlog.store import Store

    with tempfile.TemporaryDirectory(prefix="terrainlog-uibench-") as scratch:
        started = time.perf_counter()
        log = simulate(Path(scratch), robot="hexapod", duration_s=args.minutes * 60, seed=5)
        root = Path(scratch) / "store"
        code = cli(
            [
                "ingest",
                str(log.bag),
                "--profile",
                log.profile,
                "--store",
                str(root),
                "--no-progress",
            ]
        )
        assert code == 0
        cli(
            [
                "segment",
                "--store",
                str(root),
                "--kind",
                "window",
                "--param",
                "length_s=10",
                "--param",
                "stride_s=10",
            ]
        )
        print(f"store made in {time.perf_counter() - started:.0f} s")
        store = Store.open(root)

        def open_queue() -> int:
            queue = SegmentQueue.open(Store.open(root), kind="contact")
            LogViews(store)
            return len(queue.ordered(QueueFilter()))

        baseline_open, _ = best_of(3, lambda: Store.open(root).segments_table().num_rows)
        open_s, contacts = best_of(3, open_queue)

        row = store.logs_table().to_pylist()[0]
        path = store.objects.path_of(row["object_sha256"])

        def whole() -> int:
            with NormalizedLog(path) as opened:
                return sum(s.values.size for s in opened.read_all().values())

        baseline_read, values = best_of(3, whole)

        opened = Store.open(root)
        queue = SegmentQueue.open(opened, kind="window")
        app = LabelApp(
            LabelSession(opened, queue), LogViews(opened), port=free_port(), author="bench"
        )
        try:
            with browser() as chromium:
                page = open_ui(chromium, app.url)
                (view,) = wait_for_clients(app, 1)
                for channel, box in view._channel_boxes.items():
                    view.shown_channels[channel] = channel == "imu"
                    box.value = channel == "imu"
                view.step(1)
                times = []
                for _ in range(args.steps):
                    t0 = time.perf_counter()
                    view.step(1)
                    times.append(time.perf_counter() - t0)
                plotted = {c: len(p.fields) for c, p in view._plots.items()}
                seen = [_seen_by_browser(root, page, view.current, i) for i in range(5)]
        finally:
            app.stop()

    median = statistics.median(times)
    p95 = sorted(times)[int(0.95 * (len(times) - 1))]
    rows = [
        (
            "open contact queue",
            contacts,
            open_s * 1e3,
            baseline_open * 1e3,
            open_s / baseline_open,
            "< 5000 ms",
        ),
        (
            "next segment (median)",
            args.steps,
            median * 1e3,
            baseline_read * 1e3,
            median / baseline_read,
            "< 200 ms",
        ),
        (
            "next segment (p95)",
            args.steps,
            p95 * 1e3,
            baseline_read * 1e3,
            p95 / baseline_read,
            "< 200 ms",
        ),
        (
            "another writer's label on screen (max of 5)",
            len(seen),
            max(seen) * 1e3,
            POLL_MS,
            max(seen) * 1e3 / POLL_MS,
            "< 1000 ms",
        ),
    ]
    print_table(
        f"Labelling UI, simulated hexapod {args.minutes:g} min at 200 Hz ({values:,} values), "
        f"plotted {plotted}",
        ["what", "segments", "ms", "baseline ms", "ratio", "goal"],
        rows,
    )
    print(
        "baselines: reading the segments table alone (open); reading the whole log "
        "(next segment, what a whole-file tool does per log); the labels poll interval "
        "(another writer's label: committed by a second store handle, as by another process)"
    )
    write_json(
        "label_ui",
        {
            "machine": machine(),
            "minutes": args.minutes,
            "contacts": contacts,
            "open_ms": open_s * 1e3,
            "segments_table_ms": baseline_open * 1e3,
            "next_median_ms": median * 1e3,
            "next_p95_ms": p95 * 1e3,
            "whole_log_read_ms": baseline_read * 1e3,
            "plotted": plotted,
            "other_writer_ms": [t * 1e3 for t in seen],
        },
    )


POLL_MS = 250.0


def _seen_by_browser(root: Path, page: object, segment: str | None, i: int) -> float:
    """Seconds from another writer's commit to the page showing its label."""
    from terrainlog.labels.events import LabelEvent, commit_events
    from terrainlog.store import Store

    assert segment is not None
    terrain = ("ice", "snow")[i % 2]
    author = f"other{i}"
    commit_events(Store.open(root), [LabelEvent(segment, terrain, author)])
    committed = time.perf_counter()
    page.get_by_text(f"{terrain} by {author}").first.wait_for(timeout=10_000)  # type: ignore[attr-defined]
    return time.perf_counter() - committed


if __name__ == "__main__":
    main()
