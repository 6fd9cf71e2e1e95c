"""Helpers shared by the benchmarks: paths, timing, tables, JSON results, the I/O floor writer.

Not a benchmark itself. The benchmark scripts run as `python bench/<name>.py`, which puts
bench/ first on sys.path, so they import this module as `_common`.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
OUT = BENCH / "out"
DEFAULT_BOREALTC = REPO.parent / "shared" / "data" / "borealtc"


def best_of(repeat: int, fn: Callable[[], Any]) -> tuple[float, Any]:
    """The fastest of `repeat` calls of `fn` in seconds, and the last call's result."""
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def best_of_prepared(
    repeat: int, prepare: Callable[[], Any], fn: Callable[[], Any]
) -> tuple[float, Any]:
    """`best_of`, with `prepare()` called untimed before each call (to remove a cache)."""
    best, result = float("inf"), None
    for _ in range(repeat):
        prepare()
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    from importlib.metadata import PackageNotFoundError, version

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "?"

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=REPO, capture_output=True, text=True, check=True
            ).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "?"

    return {
        "git_commit": git("rev-parse", "--short", "HEAD"),
        "git_dirty_files": len(git("status", "--porcelain", "--", "terrainlog").splitlines()),
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        **{
            name: ver(name)
            for name in ("terrainlog", "numpy", "pandas", "pyarrow", "mcap", "rosbags")
        },
    }


class Timer:
    """Accumulates wall time and CPU time (this process) over several `with timer:` sections."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self._t0 = self._c0 = 0.0

    def __enter__(self) -> Timer:
        self._t0, self._c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds += time.perf_counter() - self._t0
        self.cpu_seconds += time.process_time() - self._c0


def fmt(value: Any) -> str:
    """Numbers for humans: thousands separators, 3 significant digits for small floats."""
    if isinstance(value, bool) or value is None:
        return str(value if value is not None else "-")
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        if abs(value) >= 100:
            return f"{value:.1f}"
        return f"{value:.3g}"
    return str(value)


def print_table(title: str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    cells = [list(header)] + [[fmt(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    print(f"\n{title}")
    for i, r in enumerate(cells):
        line = "  ".join(
            c.ljust(w) if j == 0 else c.rjust(w)
            for j, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        print("  " + line.rstrip())
        if i == 0:
            print("  " + "  ".join("-" * w for w in widths))


def write_json(name: str, result: dict[str, Any]) -> Path:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.json"
    path.write_text(json.dumps(result, indent=1, default=str) + "\n")
    print(f"\nresults written to {path.relative_to(REPO)}")
    return path


def check_free_space(folder: Path, needed_bytes: int) -> None:
    free = shutil.disk_usage(folder).free
    if free < needed_bytes:
        raise SystemExit(
            f"{folder}: {free / 1e9:.1f} GB free, this run needs about {needed_bytes / 1e9:.1f} GB"
        )


def normalised_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time, data) of every message of an MCAP file, in file order."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            yield channel.topic, message.log_time, message.data


def floor_write(
    out: Path, messages: Iterable[tuple[str, int, bytes]], timer: Timer
) -> tuple[int, int]:
    """Write `messages` with the mcap writer (its defaults: zstd, 1 MiB chunks, as terrainlog).

    Only the writer's own calls count in `timer`, so the messages may be streamed from another
    file. Returns (messages, payload bytes).
    """
    from mcap.writer import Writer

    count = size = 0
    with out.open("wb") as f:
        with timer:
            writer = Writer(f)
            writer.start(profile="", library="bench floor")
            schema = writer.register_schema(name="floor", encoding="", data=b"")
        channels: dict[str, int] = {}
        for topic, log_time, data in messages:
            with timer:
                cid = channels.get(topic)
                if cid is None:
                    cid = channels[topic] = writer.register_channel(
                        topic=topic, message_encoding="cdr", schema_id=schema
                    )
                writer.add_message(
                    channel_id=cid, log_time=log_time, publish_time=log_time, data=data
                )
            count += 1
            size += len(data)
        with timer:
            writer.finish()
            f.flush()
    return count, size


def run_ingest(
    sources: list[Path], profile_name: str, store_root: Path, jobs: int
) -> dict[str, Any]:
    """discover + ingest into a new store at `store_root`; the figures of the run."""
    from terrainlog.ingest import discover, ingest
    from terrainlog.profiles import load_profile
    from terrainlog.store import Store

    timer = Timer()
    with timer:
        profile = load_profile(profile_name)
        logs = discover(sources, profile)
        store = Store.open(store_root, create=True)
        outcomes = ingest(store, logs, profile, jobs=jobs)
    rows = store.logs_table().to_pylist()
    return {
        "seconds": timer.seconds,
        "cpu_s": timer.cpu_seconds,  # this process only: with jobs > 1, not the workers
        "logs": len(logs),
        "registered": len(store.log_ids()),
        "failed": [o.error for o in outcomes if o.status == "failed"],
        "clock_samples": sum(o.samples for o in outcomes),
        "source_samples": sum(o.source_samples for o in outcomes),
        "objects": [str(store.objects.path_of(r["object_sha256"])) for r in rows],
        "object_bytes": sum(r["object_bytes"] for r in rows),
    }
