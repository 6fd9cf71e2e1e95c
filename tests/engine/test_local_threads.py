"""The local engine's in-process threads (`LocalEngine(1, threads=N)`), as an ingest on two
cores uses them: tasks run at the same time, a task that fails stops the map with its error,
a map stopped early leaves no task running and starts no more, and a threaded ingest stores
what a sequential one stores."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from conftest import SAMPLE

from terrainlog.engine import LocalEngine
from terrainlog.ingest import discover, ingest
from terrainlog.profiles import load_profile
from terrainlog.store import Store

WAIT_S = 30.0  # a barrier's patience: only a map that never runs two tasks at once waits it


def test_two_threads_run_two_tasks_at_once() -> None:
    barrier = threading.Barrier(2, timeout=WAIT_S)

    def meet(item: int) -> int:
        barrier.wait()  # broken (an error) unless the other task runs meanwhile
        return item * 10

    results = dict(LocalEngine(1, threads=2).map(meet, [1, 2, 3, 4]))
    assert results == {0: 10, 1: 20, 2: 30, 3: 40}


def test_one_thread_runs_the_tasks_in_order_in_this_thread() -> None:
    seen: list[tuple[int, str]] = []

    def note(item: int) -> int:
        seen.append((item, threading.current_thread().name))
        return item

    assert [p for p, _ in LocalEngine(1).map(note, [5, 6, 7])] == [0, 1, 2]
    assert seen == [(i, threading.current_thread().name) for i in (5, 6, 7)]


def test_a_failing_task_stops_the_map_with_its_error_and_no_task_starts_after() -> None:
    started: list[int] = []
    lock = threading.Lock()

    def task(item: int) -> int:
        with lock:
            started.append(item)
        if item == 0:
            raise ValueError("task 0 failed")
        time.sleep(0.05)
        return item

    with pytest.raises(ValueError, match="task 0 failed"):
        list(LocalEngine(1, threads=2).map(task, list(range(200))))
    count = len(started)
    time.sleep(0.3)  # time enough for a task the pool still held to start and note itself
    assert len(started) == count
    assert count < 200


def test_a_map_closed_early_waits_for_its_running_tasks() -> None:
    running = threading.Event()
    done: list[int] = []

    def slow(item: int) -> int:
        if item > 0:
            running.set()
            time.sleep(0.3)
            done.append(item)
        return item

    mapped = LocalEngine(1, threads=2).map(slow, [0, 1, 2, 3])
    next(mapped)  # task 0 returns at once; task 1 is running
    assert running.wait(WAIT_S)
    mapped.close()
    finished = list(done)
    time.sleep(0.5)
    assert done == finished  # nothing ran on after the close returned
    assert 1 in finished


def test_a_pool_of_processes_is_not_made_threaded() -> None:
    pool = LocalEngine(3)
    assert pool.threaded(2) is pool
    assert LocalEngine(1).threaded(2).threads == 2


def _stored(store: Store) -> tuple[list[tuple[str, str, int]], list[str]]:
    logs = store.logs.read(columns=["log_id", "object_sha256", "sample_count"]).to_pylist()
    segments = store.segments.read(columns=["segment_id"]).column("segment_id").to_pylist()
    return sorted((r["log_id"], r["object_sha256"], r["sample_count"]) for r in logs), sorted(
        segments
    )


def test_a_threaded_ingest_stores_what_a_sequential_one_stores(tmp_path: Path) -> None:
    profile = load_profile("husky-borealtc")
    logs = discover([SAMPLE], profile)
    assert len(logs) > 1
    stored = []
    for threads in (1, 2):
        store = Store.open(tmp_path / f"threads-{threads}", create=True)
        outcomes = ingest(store, logs, profile, threads=threads)
        assert [o.status for o in outcomes] == ["ingested"] * len(logs)
        assert [o.path for o in outcomes] == [str(log.path) for log in logs]  # the logs' order
        stored.append(_stored(store))
    assert stored[0] == stored[1]
    assert stored[0][0] and stored[0][1]
