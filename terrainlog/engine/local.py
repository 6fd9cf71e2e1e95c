"""The local engine: tasks in this process (in order, or in a few threads), or in a pool of
this machine's processes."""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from typing import Any, TypeVar

from terrainlog.engine.base import Engine

__all__ = ["LocalEngine", "die_with"]

T = TypeVar("T")
R = TypeVar("R")


class LocalEngine(Engine):
    """`jobs` processes of this machine; one job runs every task in this process, in order,
    or in `threads` threads of it (for tasks that are thread-safe and spend their time where
    the GIL is released: parsing, hashing, compressing, numpy).

    `start_method` is the pool's multiprocessing start method: "forkserver" where the
    workers' tasks may use native runtimes the parent holds (Delta Lake's), "fork" where they
    do not (an ingest's reading: workers start in milliseconds, not a second), None for the
    platform's default. Workers exit when this process dies (`die_with`)."""

    name = "local"

    def __init__(
        self, jobs: int = 1, *, threads: int = 1, start_method: str | None = "forkserver"
    ) -> None:
        self.jobs = max(1, jobs)
        self.threads = max(1, threads)
        self.start_method = start_method

    def threaded(self, threads: int) -> LocalEngine:
        """This engine with its in-process tasks in `threads` threads (itself when it runs
        tasks in worker processes)."""
        if self.jobs > 1:
            return self
        return LocalEngine(1, threads=threads, start_method=self.start_method)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "address": "local", "workers": self.jobs}

    def map(
        self, fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...] = ()
    ) -> Iterator[tuple[int, R]]:
        if self.jobs <= 1 and self.threads > 1 and len(items) > 1:
            yield from _in_threads(fn, items, shared, self.threads)
            return
        if self.jobs <= 1 or len(items) <= 1:
            for position, item in enumerate(items):
                yield position, fn(item, *shared)
            return
        import multiprocessing  # here: a one-job run (most CLI ingests) never needs it
        from concurrent.futures import ProcessPoolExecutor

        context = multiprocessing.get_context(self.start_method)
        with ProcessPoolExecutor(
            max_workers=min(self.jobs, len(items)),
            mp_context=context,
            initializer=die_with,
            initargs=(os.getpid(),),
        ) as pool:
            futures = {pool.submit(fn, item, *shared): i for i, item in enumerate(items)}
            for future in as_completed(futures):
                yield futures[future], future.result()


def _in_threads(
    fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...], threads: int
) -> Iterator[tuple[int, R]]:
    """`fn` over `items` in `threads` threads, as each finishes. When the caller stops early
    (an error, Ctrl-C, the generator closed), tasks not started are dropped and the running
    ones finish before this returns, so none writes after its caller has cleaned up."""
    pool = ThreadPoolExecutor(max_workers=min(threads, len(items)), thread_name_prefix="local")
    try:
        futures: dict[Future[R], int] = {
            pool.submit(fn, item, *shared): i for i, item in enumerate(items)
        }
        for future in as_completed(futures):
            yield futures[future], future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def die_with(pid: int) -> None:
    """Worker initializer: exit as soon as process `pid` (the parent) is gone, so a SIGKILLed
    ingest leaves no workers (nor, once they are gone, its fork server and resource tracker)
    behind. A fork server's workers are its children, not ours, so a parent-death signal
    would not do."""

    def watch() -> None:
        try:
            handle = os.pidfd_open(pid)
        except (AttributeError, OSError):  # not Linux >= 5.3: poll instead
            while _alive(pid):
                time.sleep(0.5)
        else:
            select.select([handle], [], [])  # readable once the process has exited
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
