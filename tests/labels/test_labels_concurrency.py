"""Label writers in several processes at once, and a writer killed mid-stream."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pyarrow.compute as pc
import pytest
from labelsupport import sample_store, segment_ids

from terrainlog.labels import LabelEvent, append_events, read_events
from terrainlog.store import Store

WRITER = Path(__file__).with_name("label_writer.py")


@pytest.fixture
def root(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sample_store(tmp_path_factory, tmp_path)


def start(root: Path, names: list[str], count: int, *extra: str) -> list[subprocess.Popen[str]]:
    """Writers that have opened the store and wait for `go`."""
    procs = [
        subprocess.Popen(
            [sys.executable, str(WRITER), str(root), name, str(count), *extra],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for name in names
    ]
    for proc in procs:
        assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    return procs


def go(procs: list[subprocess.Popen[str]]) -> None:
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()


def commits(output: str) -> list[tuple[str, int]]:
    """(event id, attempts) of every `committed` line."""
    return [(w[1], int(w[2])) for w in (line.split() for line in output.splitlines())]


def human_events(root: Path) -> list[dict[str, object]]:
    events = read_events(Store.open(root))
    return events.filter(pc.equal(events.column("origin"), "human")).to_pylist()


def run_writers(root: Path, writers: int, count: int, *extra: str) -> dict[str, float]:
    names = [f"w{k}" for k in range(writers)]
    procs = start(root, names, count, *extra)
    began = time.monotonic()
    go(procs)
    outputs = [proc.communicate(timeout=120)[0] for proc in procs]
    seconds = time.monotonic() - began
    assert [proc.returncode for proc in procs] == [0] * writers
    reported = [c for out in outputs for c in commits(out)]
    stored = human_events(root)
    ids = Counter(str(e["event_id"]) for e in stored)
    assert len(reported) == writers * count
    assert set(ids) == {event_id for event_id, _ in reported}
    assert max(ids.values()) == 1
    assert {e["note"] for e in stored} == {f"{n} #{i}" for n in names for i in range(count)}
    figures = {
        "writers": writers,
        "events": len(stored),
        "lost": writers * count - len(ids),
        "duplicates": len(stored) - len(ids),
        "retried commits": sum(a > 1 for _, a in reported),
        "most attempts": max(a for _, a in reported),
        "seconds": round(seconds, 2),
    }
    print(figures)
    return figures


def test_concurrent_writers_lose_no_event(root: Path) -> None:
    figures = run_writers(root, 4, 25)
    assert (figures["events"], figures["lost"], figures["duplicates"]) == (100, 0, 0)


def test_lost_commit_races_are_retried_until_they_land(root: Path) -> None:
    # delta-rs's own retries off (0), so every lost race goes through terrainlog's backoff.
    # How many races three processes lose is the scheduler's to say (none, at times, on a
    # loaded machine): the next test loses one for certain.
    figures = run_writers(root, 3, 12, "0", "40")
    assert (figures["events"], figures["lost"], figures["duplicates"]) == (36, 0, 0)


def test_a_commit_that_loses_a_real_race_is_tried_again_and_lands_once(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another writer's commit lands between a writer's look at the newest version and its
    commit: a real conflict in the Delta log (delta-rs's retries off), so terrainlog's own
    backoff tries again and the event lands once, beside the other writer's."""
    from terrainlog.labels import events as events_module
    from terrainlog.store import tables

    mine, other = Store.open(root), Store.open(root)
    segments = sorted(events_module.known_segment_ids(mine))
    real = tables.write_deltalake
    theirs: list[str] = []

    def the_other_writer_first(*args: object, **kwargs: object) -> object:
        if not theirs:
            theirs.append("racing")
            done = append_events(other, [LabelEvent(segments[1], "mud", "bob")])
            theirs[:] = done.event_ids
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(events_module, "DELTA_RETRIES", 0)
    monkeypatch.setattr(events_module, "BACKOFF_S", 0.001)
    monkeypatch.setattr(tables, "write_deltalake", the_other_writer_first)
    done = append_events(mine, [LabelEvent(segments[0], "snow", "ann")])
    assert done.attempts == 2 and len(theirs) == 1
    ids = Counter(str(e["event_id"]) for e in human_events(root))
    assert ids == {done.event_ids[0]: 1, theirs[0]: 1}


def kill_mid_stream(root: Path, name: str, after: int, delay_s: float) -> list[str]:
    """Start a writer, SIGKILL it `delay_s` after its `after`-th commit; returns the ids it
    reported as committed."""
    (proc,) = start(root, [name], 10_000)
    go([proc])
    assert proc.stdout is not None
    reported = [proc.stdout.readline() for _ in range(after)]
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    # The rest through the same buffered reader: `communicate()` reads the raw pipe and
    # misses lines `readline` had already buffered, which made reported commits look lost.
    rest = proc.stdout.read()
    assert proc.wait(timeout=30) == -signal.SIGKILL
    assert proc.stdin is not None
    proc.stdin.close()
    return [event_id for event_id, _ in commits("".join(reported) + rest)]


def test_writer_killed_mid_stream_leaves_a_whole_store(root: Path) -> None:
    reported = {
        name: kill_mid_stream(root, name, after, delay)
        for name, after, delay in [("k0", 5, 0.0), ("k1", 8, 0.011), ("k2", 6, 0.023)]
    }
    store = Store.open(root)
    stored = human_events(root)
    ids = Counter(str(e["event_id"]) for e in stored)
    assert max(ids.values()) == 1
    for name, mine in reported.items():
        notes = sorted(int(str(e["note"]).split("#")[1]) for e in stored if e["author"] == name)
        assert set(mine) <= set(ids)
        # Nothing it confirmed is lost, and what landed are its first events: at most the one
        # whose commit landed before the kill stopped its report goes unreported (a report
        # line is one write to the pipe, whole or not at all).
        assert notes == list(range(len(notes)))
        assert len(mine) <= len(notes) <= len(mine) + 1
    append_events(store, [LabelEvent(segment_ids(root)[0], "ice", "after")])
    assert len(human_events(root)) == len(stored) + 1
    try:
        from terrainlog.store.verify import verify
    except ImportError:
        pytest.skip("terrainlog.store.verify is not there yet: `store verify` not checked")
    assert verify(store) == []
