"""The local engine: tasks in this process, or in a pool of this machine's processes."""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import as_completed
from typing import Any, TypeVar

from terrainlog.engine.base import Engine

__all__ = ["LocalEngine", "die_with"]

T = TypeVar("T")
R = TypeVar("R")


class LocalEngine(Engine):
    """`jobs` processes of this machine; one job runs every task in this process, in order.

    `start_method` is the pool's multiprocessing start method: "forkserver" where the parent
    holds native runtimes that must not be forked (Delta Lake's), None for the platform's
    default. Workers exit when this process dies (`die_with`)."""

    name = "local"

    def __init__(self, jobs: int = 1, *, start_method: str | None = "forkserver") -> None:
        self.jobs = max(1, jobs)
        self.start_method = start_method

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "address": "local", "workers": self.jobs}

    def map(
        self, fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...] = ()
    ) -> Iterator[tuple[int, R]]:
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


def die_with(pid: int) -> None:
    """Worker initializer: exit as soon as process `pid` (the parent) is gone, so a SIGKILLed
    ingest leaves no workers (nor, once they are gone, its fork server and resource tracker)
    behind. The workers' parent is the fork server, so a parent-death signal would not do."""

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
