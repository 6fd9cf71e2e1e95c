"""What the label server's threads are doing, a watchdog that reports one stuck, and a stop
that never waits longer than it was given.

- `Activity` records, per thread, what it is busy with and since when: every view lock
  (`ViewLock`) records the wait for it and the time it is held, the poller and the notifier
  record each round. An idle thread (waiting for work, for the next poll) records nothing.
- `Watchdog`: a daemon thread that, every second, looks for a thread busy with one thing
  for more than `stuck_s` seconds; it prints one line naming the thread and what it waits
  for, then every thread's stack (`faulthandler.dump_traceback`), once per stuck episode.
  `terrainlog label` starts it when `$TERRAINLOG_LABEL_WATCHDOG_S` is set (seconds).
- `exit_by`: a daemon timer that ends the process (`os._exit`) at a deadline unless it is
  cancelled first, so a SIGTERM stops the server even when a thread never returns (a
  callback stuck on a lock, a hung file system): the interpreter's own exit would wait for
  viser's callback threads forever.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

__all__ = [
    "ACTIVITY",
    "WATCHDOG_ENV",
    "Activity",
    "Busy",
    "ViewLock",
    "Watchdog",
    "exit_by",
    "watchdog_from_env",
]

WATCHDOG_ENV = "TERRAINLOG_LABEL_WATCHDOG_S"


@dataclass(frozen=True)
class Busy:
    thread: str
    what: str
    seconds: float


class Activity:
    """What each thread is busy with (a stack per thread: the outermost is the oldest)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._busy: dict[int, list[tuple[str, float]]] = {}
        self._names: dict[int, str] = {}

    @contextlib.contextmanager
    def busy(self, what: str) -> Iterator[None]:
        token = self.enter(what)
        try:
            yield
        finally:
            self.leave(token)

    def enter(self, what: str) -> tuple[int, int]:
        ident = threading.get_ident()
        with self._lock:
            stack = self._busy.setdefault(ident, [])
            stack.append((what, time.monotonic()))
            self._names[ident] = threading.current_thread().name
            return ident, len(stack) - 1

    def leave(self, token: tuple[int, int]) -> None:
        ident, depth = token
        with self._lock:
            stack = self._busy.get(ident, [])
            del stack[depth:]
            if not stack:
                self._busy.pop(ident, None)

    def stuck(self, longer_than_s: float) -> list[Busy]:
        """Threads busy with one thing for more than `longer_than_s` seconds: the innermost
        thing they do (what they wait for), timed from the outermost (since when)."""
        now = time.monotonic()
        found = []
        with self._lock:
            for ident, stack in self._busy.items():
                if stack and now - stack[0][1] > longer_than_s:
                    found.append(Busy(self._names.get(ident, "?"), stack[-1][0], now - stack[0][1]))
        return found


ACTIVITY = Activity()  # the process's: every server in it records here


class ViewLock:
    """A re-entrant lock that records, in `ACTIVITY`, the wait for it and its holding."""

    def __init__(self, name: str, activity: Activity = ACTIVITY) -> None:
        self.name = name
        self._lock = threading.RLock()
        self._activity = activity
        self._local = threading.local()

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        held: list[tuple[int, int]] = getattr(self._local, "held", [])
        if held:  # already this thread's: no new record
            self._lock.acquire()
            held.append(held[-1])
            return True
        token = self._activity.enter(f"waiting for {self.name}")
        got = self._lock.acquire(blocking, timeout)
        self._activity.leave(token)
        if got:
            self._local.held = [self._activity.enter(f"holding {self.name}")]
        return got

    def release(self) -> None:
        held: list[tuple[int, int]] = self._local.held
        token = held.pop()
        if not held:
            self._activity.leave(token)
        self._lock.release()

    def __enter__(self) -> ViewLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class Watchdog:
    """Reports threads stuck for more than `stuck_s` (see the module's text)."""

    def __init__(
        self, stuck_s: float, activity: Activity = ACTIVITY, out: IO[str] | None = None
    ) -> None:
        self.stuck_s = stuck_s
        self.activity = activity
        self.out = out or sys.stderr
        self.reported: list[Busy] = []
        self._stop = threading.Event()
        self._seen: set[tuple[str, str]] = set()
        self._thread = threading.Thread(target=self._run, name="label-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        while not self._stop.wait(min(1.0, self.stuck_s / 4)):
            stuck = self.activity.stuck(self.stuck_s)
            now = {(b.thread, b.what) for b in stuck}
            new = [b for b in stuck if (b.thread, b.what) not in self._seen]
            self._seen = now  # an episode that ended may be reported again if it recurs
            for busy in new:
                self.reported.append(busy)
                print(
                    f"terrainlog label: watchdog: thread {busy.thread} stuck "
                    f"{busy.seconds:.1f} s: {busy.what}",
                    file=self.out,
                    flush=True,
                )
            if new:
                with contextlib.suppress(Exception):
                    faulthandler.dump_traceback(self.out, all_threads=True)


def watchdog_from_env() -> Watchdog | None:
    """A watchdog at `$TERRAINLOG_LABEL_WATCHDOG_S` seconds, or None when it is not set."""
    value = os.environ.get(WATCHDOG_ENV, "").strip()
    if not value:
        return None
    try:
        seconds = float(value)
    except ValueError:
        print(f"terrainlog: warning: ${WATCHDOG_ENV}={value!r} is not seconds", file=sys.stderr)
        return None
    return Watchdog(seconds) if seconds > 0 else None


def exit_by(seconds: float, code: int = 0, activity: Activity = ACTIVITY) -> Any:
    """A daemon timer that ends the process with `code` in `seconds` (its `cancel` stops
    it), first naming on stderr the threads still busy."""

    def end() -> None:
        busy = activity.stuck(0.0)
        named = "; ".join(f"{b.thread}: {b.what} ({b.seconds:.1f} s)" for b in busy)
        print(
            f"terrainlog label: stopped after {seconds:.1f} s with threads still busy"
            + (f": {named}" if named else ""),
            file=sys.stderr,
            flush=True,
        )
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os._exit(code)

    timer = threading.Timer(seconds, end)
    timer.daemon = True
    timer.start()
    return timer
