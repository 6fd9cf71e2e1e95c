"""The label server's table maintenance runs beside the labellers, never in their key's path
(`store.maintenance.Maintainer`): with a compaction due and held half-way, labels go on
landing; once it is let go, the table is compacted and every label is there. On a real
store, with the real compaction (held only by a gate in front of it)."""

from __future__ import annotations

import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import simulated_store

from terrainlog.label_ui import LabelSession, QueueFilter, SegmentQueue
from terrainlog.labels import current_labels
from terrainlog.store import Store, maintenance
from terrainlog.store.damage import scan_table
from terrainlog.store.maintenance import Maintainer, Settings

WAIT_S = 60.0  # generous: what a loaded machine may need; a pass never waits it
COMPACT_AT = 4


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_store(tmp_path_factory.mktemp("ui-maintenance"), seed=5)


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Store:
    shutil.copytree(base_store, tmp_path / "store")
    return Store.open(tmp_path / "store")


class Gate:
    """Holds `optimize_table` (the real one runs once the gate opens) and says which thread
    reached it."""

    def __init__(self, real: Callable[..., Any]) -> None:
        self.real = real
        self.reached = threading.Event()
        self.opened = threading.Event()
        self.threads: list[str] = []

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        self.threads.append(threading.current_thread().name)
        self.reached.set()
        assert self.opened.wait(WAIT_S), "the test never opened the gate"
        return self.real(*args, **kwargs)


@pytest.fixture
def gate(monkeypatch: pytest.MonkeyPatch) -> Iterator[Gate]:
    held = Gate(maintenance.optimize_table)
    monkeypatch.setattr(maintenance, "optimize_table", held)
    yield held
    held.opened.set()


def live_files(store: Store) -> int:
    return len(scan_table(store.labels.path).live)


def test_labels_land_while_the_compaction_they_made_due_runs(store: Store, gate: Gate) -> None:
    settings = Settings(compact_at=COMPACT_AT, retention_hours=maintenance.MIN_RETENTION_HOURS)
    maintainer = Maintainer(settings)
    session = LabelSession(store, SegmentQueue.open(store, kind="patch"))
    session.maintain = maintainer
    ids = session.queue.ordered(QueueFilter())[: COMPACT_AT + 3]
    try:
        for segment in ids[: COMPACT_AT + 1]:  # the table's small files reach COMPACT_AT
            session.label([segment], "sand", "ann")
        assert gate.reached.wait(WAIT_S)
        assert gate.threads == ["table-maintenance"]  # not the labeller's thread
        for segment in ids[COMPACT_AT + 1 :]:  # the compaction holds: labels still land
            session.label([segment], "grass", "bob")
        landed = {r["segment_id"]: r["label"] for r in current_labels(store).to_pylist()}
        assert [landed.get(s) for s in ids] == ["sand"] * (COMPACT_AT + 1) + ["grass"] * 2
        before = live_files(store)
        gate.opened.set()
        wait_until(maintainer.idle)
    finally:
        maintainer.stop(timeout_s=WAIT_S)
    assert maintainer.runs >= 1
    fresh = Store.open(store.root)
    assert live_files(fresh) < before  # compacted, beside the labels that came meanwhile
    again = {r["segment_id"]: r["label"] for r in current_labels(fresh).to_pylist()}
    assert [again.get(s) for s in ids] == [landed[s] for s in ids]


def test_a_session_without_a_maintainer_maintains_in_its_own_thread(
    store: Store, gate: Gate, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TERRAINLOG_COMPACT_AT", str(COMPACT_AT))
    gate.opened.set()
    session = LabelSession(store, SegmentQueue.open(store, kind="patch"))
    for segment in session.queue.ordered(QueueFilter())[: COMPACT_AT + 1]:
        session.label([segment], "sand", "ann")
    assert gate.threads == [threading.current_thread().name]


def test_a_stopped_maintainer_runs_nothing_more(store: Store, gate: Gate) -> None:
    maintainer = Maintainer(Settings(compact_at=1))
    maintainer.stop(timeout_s=WAIT_S)
    session = LabelSession(store, SegmentQueue.open(store, kind="patch"))
    session.maintain = maintainer
    for segment in session.queue.ordered(QueueFilter())[:3]:
        session.label([segment], "sand", "ann")
    assert maintainer.runs == 0 and not gate.threads


def wait_until(done: Callable[[], bool]) -> None:
    finished = threading.Event()
    for _ in range(int(WAIT_S / 0.05)):
        if done():
            finished.set()
            break
        finished.wait(0.05)
    assert finished.is_set(), "the maintainer never went idle"
