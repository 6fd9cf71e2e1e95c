"""Ingest commits: batches committed in a thread beside the reading, one sync per batch after
its renames and before its Delta commits, a kill in the middle of a later batch keeping the
batches before it, a failed batch stopping the ingest, one log found twice stored once."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
import pytest
from store_helpers import REPO

from terrainlog.errors import StoreError
from terrainlog.ingest import discover, ingest
from terrainlog.ingest import run as ingest_run
from terrainlog.profiles import load_profile
from terrainlog.store import Store, Table, journal, objects
from terrainlog.store.verify import verify

# A child ingest of the sample in batches of two logs that SIGKILLs itself at one step of
# the second batch's commit (its commit thread), while its main thread reads the next logs.
KILLED_INGEST = """
import os, signal, sys
from pathlib import Path
from terrainlog.ingest import discover, ingest, run
from terrainlog.profiles import load_profile
from terrainlog.store import Store, Table, journal, objects

run.COMMIT_EVERY = run.COMMIT_AT_MOST = 2  # batches of two, however slow the committer
batch = [0]
wanted = sys.argv[3]

def kill_if(step):
    if batch[0] == 2 and step == wanted:
        os.kill(os.getpid(), signal.SIGKILL)

def before(step, fn):
    def wrapped(*args, **kwargs):
        kill_if(step)
        return fn(*args, **kwargs)
    return wrapped

commit_logs = Store.commit_logs
def counted(self, staged, *args, **kwargs):
    batch[0] += 1
    print(len(staged), flush=True)
    return commit_logs(self, staged, *args, **kwargs)
Store.commit_logs = counted
journal.write_synced = before("journal", journal.write_synced)
objects.ObjectStore.place = before("place", objects.ObjectStore.place)
Store.sync = before("sync", Store.sync)
append = Table.append
def append_at(self, *args, **kwargs):
    kill_if("append:" + self.path.name)
    version = append(self, *args, **kwargs)
    kill_if("after:" + self.path.name)
    return version
Table.append = append_at

profile = load_profile("husky-borealtc")
ingest(Store.open(sys.argv[2], create=True), discover([Path(sys.argv[1])], profile), profile)
"""


def batches_of_two(monkeypatch: pytest.MonkeyPatch) -> None:
    """Commit every two logs, never more: under load a batch would otherwise grow while the
    committer warms up or commits the one before (up to COMMIT_AT_MOST)."""
    monkeypatch.setattr(ingest_run, "COMMIT_EVERY", 2)
    monkeypatch.setattr(ingest_run, "COMMIT_AT_MOST", 2)


def consistent_logs(root: Path) -> int:
    """Open (recovering), check that nothing is half-written or left over; the log count."""
    store = Store.open(root)
    assert verify(store) == []
    assert list((root / "tmp").iterdir()) == []
    assert list((root / "journal").iterdir()) == []
    return len(store.log_ids())


@pytest.mark.parametrize(
    ("step", "batches_kept"),
    [("sync", 1), ("append:logs", 1), ("after:logs", 2)],
)
def test_a_kill_in_a_later_batch_keeps_the_batches_before_it(
    tmp_path: Path, sample_dir: Path, step: str, batches_kept: int
) -> None:
    root = tmp_path / "store"
    child = [sys.executable, "-c", KILLED_INGEST, str(sample_dir), str(root), step]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(child, env=env, capture_output=True, check=False, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    sizes = [int(line) for line in proc.stdout.decode().split()]
    assert sizes == [2, 2]
    logs = sum(sizes[:batches_kept])
    assert consistent_logs(root) == logs
    if step == "append:logs":  # the rest lands on the next ingest
        profile = load_profile("husky-borealtc")
        outcomes = ingest(Store.open(root), discover([sample_dir], profile), profile)
        assert sorted(o.status for o in outcomes).count("unchanged") == logs
        assert consistent_logs(root) == 6


def test_one_sync_per_batch_after_its_renames_before_its_delta_commits(
    tmp_path: Path, sample_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    steps: list[str] = []

    def spy(step: str, fn: Any) -> Any:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            steps.append(step if step != "append" else f"append {args[0].path.name}")
            return fn(*args, **kwargs)

        return wrapped

    batches_of_two(monkeypatch)
    monkeypatch.setattr(journal, "write_synced", spy("journal", journal.write_synced))
    monkeypatch.setattr(objects.ObjectStore, "place", spy("place", objects.ObjectStore.place))
    monkeypatch.setattr(Store, "sync", spy("sync", Store.sync))
    monkeypatch.setattr(Table, "append", spy("append", Table.append))
    profile = load_profile("husky-borealtc")
    store = Store.open(tmp_path / "store", create=True)
    steps.clear()
    outcomes = ingest(store, discover([sample_dir], profile), profile)
    assert [o.status for o in outcomes] == ["ingested"] * 6
    squeezed = [s for i, s in enumerate(steps) if s != "place" or steps[i - 1] != "place"]
    batch = ["journal", "place", "sync", "append segments", "append labels", "append logs"]
    assert squeezed == batch * 3
    assert steps.count("place") == sum(1 + len(row["source_files"]) for row in logs_of(store))
    assert consistent_logs(store.root) == 6


def logs_of(store: Store) -> list[dict[str, Any]]:
    return list(store.logs_table().to_pylist())


def test_a_failed_batch_stops_the_ingest_and_keeps_the_batches_before(
    tmp_path: Path, sample_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    commit_logs = Store.commit_logs
    calls = [0]

    def second_fails(self: Store, *args: Any, **kwargs: Any) -> list[str]:
        calls[0] += 1
        if calls[0] == 2:
            raise StoreError(f"{self.root}: no space left on the device (injected)")
        return commit_logs(self, *args, **kwargs)

    batches_of_two(monkeypatch)
    monkeypatch.setattr(Store, "commit_logs", second_fails)
    profile = load_profile("husky-borealtc")
    root = tmp_path / "store"
    with pytest.raises(StoreError, match="no space left"):
        ingest(Store.open(root, create=True), discover([sample_dir], profile), profile)
    assert calls[0] == 2  # no batch after the one that failed
    assert consistent_logs(root) == 2


def test_a_log_found_twice_in_one_ingest_is_stored_once(tmp_path: Path, sample_dir: Path) -> None:
    for place in ("a", "b"):
        shutil.copytree(sample_dir / "SNOW", tmp_path / "data" / place / "SNOW")
    profile = load_profile("husky-borealtc")
    store = Store.open(tmp_path / "store", create=True)
    outcomes = ingest(store, discover([tmp_path / "data"], profile), profile)
    assert sorted(o.status for o in outcomes) == ["ingested", "unchanged"]
    (twice,) = [o for o in outcomes if o.status == "unchanged"]
    assert any("already ingested by this run" in w for w in twice.warnings)
    assert consistent_logs(store.root) == 1


def test_the_first_batch_goes_at_first_commit_logs_and_the_rest_at_commit_every(
    tmp_path: Path, sample_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sizes: list[int] = []
    commit_logs = Store.commit_logs

    def counted(self: Store, staged: Any, *args: Any, **kwargs: Any) -> list[str]:
        sizes.append(len(staged))
        assert all(isinstance(s.segments, pa.Table) for s in staged)  # made by the reader
        return commit_logs(self, staged, *args, **kwargs)

    # the first batch at two logs whether or not the committer is still warming up; later
    # ones at a hundred, which six logs never reach: the other four go at the end, together
    monkeypatch.setattr(ingest_run, "FIRST_COMMIT", 2)
    monkeypatch.setattr(ingest_run, "COMMIT_AT_MOST", 2)
    monkeypatch.setattr(ingest_run, "COMMIT_EVERY", 100)
    monkeypatch.setattr(Store, "commit_logs", counted)
    profile = load_profile("husky-borealtc")
    store = Store.open(tmp_path / "store", create=True)
    outcomes = ingest(store, discover([sample_dir], profile), profile)
    assert [o.status for o in outcomes] == ["ingested"] * 6
    assert sizes == [2, 4]
    assert consistent_logs(store.root) == 6
    segments = store.segments_table()
    assert segments.num_rows == sum(o.segments for o in outcomes)
    labelled = [s for s in segments.to_pylist() if s["label"]]
    events = store.labels.read().to_pylist()
    assert {e["segment_id"] for e in events} == {s["segment_id"] for s in labelled}
    assert {e["author"] for e in events} == {"source"}
