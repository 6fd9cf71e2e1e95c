"""`Store.transaction`: a SIGKILL at any step leaves the store as before or as after; stores
created by several processes at once are one store."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pytest
from deltalake.exceptions import DeltaError
from store_helpers import REPO, ingest_into

from terrainlog.errors import StoreError
from terrainlog.store import Store, Table
from terrainlog.store.verify import verify

WRITER = Path(__file__).with_name("txn_writer.py")
NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("txn") / "store"
    ingest_into(root, SAMPLE / "ICE")
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    shutil.copytree(template, tmp_path / "store")
    return tmp_path / "store"


def writer(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, str(WRITER), *args],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stderr=subprocess.PIPE,
    )


def objects_of(root: Path) -> set[str]:
    return {p.parent.name + p.name for p in (root / "objects").rglob("*") if p.is_file()}


def state(root: Path) -> tuple[list[str], list[str], set[str]]:
    store = Store.open(root)  # recovers
    runs = store.runs.read().column("run_id").to_pylist()
    events = store.labels.read().column("event_id").to_pylist()
    return runs, [e for e in events if e.startswith("model-")], objects_of(root)


@pytest.mark.parametrize("kill_at", [1, 2, 3, 4, 5, 6, 0])
def test_a_kill_at_any_step_leaves_the_store_as_before_or_after(root: Path, kill_at: int) -> None:
    before = objects_of(root)
    proc = writer("train", str(root), str(kill_at))
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == (0 if kill_at == 0 else -signal.SIGKILL), err.decode()
    runs, events, present = state(root)
    if kill_at in (1, 2, 3, 4, 5):  # before the commit point, the run row: rolled back
        assert (runs, events, present) == ([], [], before)
    else:  # the run row landed: rolled forward (or simply done)
        assert runs == ["r1"] and events == ["model-r1-event"]
        assert len(present - before) == 2 and before <= present
    assert list((root / "journal").iterdir()) == []
    assert verify(Store.open(root)) == []


@pytest.mark.parametrize("kill_at", [4, 6])
def test_verify_right_after_a_kill_names_the_unfinished_transaction_once(
    root: Path, kill_at: int
) -> None:
    """Before any command has recovered: the journal entry (and the staging folder) are
    `writer-leftover`, saying what the next command does; the objects it placed are its
    own, not orphans."""
    from terrainlog.store.verify import verify_root

    proc = writer("train", str(root), str(kill_at))
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    _store, faults = verify_root(root)  # read-only: nothing recovered
    assert {f.code for f in faults} == {"writer-leftover"}, [str(f) for f in faults]
    (entry,) = [str(f) for f in faults if "journal/" in str(f)]
    assert "with the 2 objects it placed: the next command that opens the store rolls it" in entry
    state(root)  # any command recovers
    assert verify(Store.open(root)) == []


def test_an_error_in_the_body_writes_nothing(root: Path) -> None:
    store = Store.open(root)
    staged = root / "tmp" / "model"
    staged.write_bytes(b"model bytes")
    before = objects_of(root)
    notes = Table(root / "tables" / "notes", NOTES)
    with pytest.raises(RuntimeError), store.transaction("fails") as tx:
        tx.place_object(staged)
        tx.append(notes, [{"note_id": "n1", "text": "x"}])
        raise RuntimeError("fitting failed")
    assert objects_of(root) == before and not notes.exists()
    staged.unlink()


def test_a_failed_step_rolls_back_the_steps_before_it(root: Path) -> None:
    store = Store.open(root)
    staged = root / "tmp" / "model"
    staged.write_bytes(b"model bytes")
    before = objects_of(root)
    notes = Table(root / "tables" / "notes", NOTES)
    with pytest.raises(DeltaError), store.transaction("bad second step") as tx:
        tx.place_object(staged)
        tx.append(notes, [{"note_id": "n1", "text": "x"}])
        tx.append(store.runs, [{"run_id": "r9"}])  # lacks required columns: fails to append
    assert objects_of(root) == before
    assert notes.read().num_rows == 0  # the first append landed, then was rolled back
    assert list((root / "journal").iterdir()) == []
    assert verify(Store.open(root)) == []


def test_keys_already_present_are_refused_before_anything_is_written(root: Path) -> None:
    store = Store.open(root)
    notes = Table(root / "tables" / "notes", NOTES)
    with store.transaction("first") as tx:
        tx.append(notes, [{"note_id": "n1", "text": "x"}])
    version = notes.version()
    with pytest.raises(StoreError, match="rows of this 'again' are there already"):
        with store.transaction("again") as tx:
            tx.append(notes, [{"note_id": "n2", "text": "y"}, {"note_id": "n1", "text": "z"}])
    assert notes.version() == version
    assert notes.read().column("note_id").to_pylist() == ["n1"]


def test_keys_another_writer_added_after_planning_are_refused(root: Path) -> None:
    """The journal's check after a commit's planning lookup of the same ids (which it may
    reuse) still sees what another writer committed in between."""
    store = Store.open(root)
    notes = Table(root / "tables" / "notes", NOTES)
    with store.transaction("first") as tx:
        tx.append(notes, [{"note_id": "n1", "text": "x"}])
    assert notes.present("note_id", ["n1", "n2"]) == {"n1"}  # the plan: n2 is new
    Table(notes.path, NOTES).append([{"note_id": "n2", "text": "other"}], "another writer")
    version = notes.version()
    with pytest.raises(StoreError, match="rows of this 'planned' are there already"):
        with store.transaction("planned") as tx:
            tx.append(notes, [{"note_id": "n2", "text": "y"}])
    assert notes.version() == version


def test_the_lock_is_reentrant_within_a_store(root: Path) -> None:
    store = Store.open(root)
    with store.lock(), store.lock(), store.transaction("nested") as tx:
        tx.append(Table(root / "tables" / "notes", NOTES), [{"note_id": "n1", "text": "x"}])
    assert store._held == 0


def test_processes_creating_one_store_at_once_all_get_it(tmp_path: Path) -> None:
    root, go = tmp_path / "new-store", tmp_path / "go"
    names = [f"p{k}" for k in range(4)]
    procs = [writer("create", str(root), name, str(go)) for name in names]
    go.touch()
    for proc in procs:
        _out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()
    store = Store.open(root)
    notes = Table(root / "tables" / "notes", NOTES).read().column("note_id").to_pylist()
    assert sorted(notes) == names
    assert verify(store) == []


def test_an_interrupted_creation_is_finished_and_a_user_folder_left_alone(tmp_path: Path) -> None:
    half = tmp_path / "half"
    for sub in ("objects/sha256", "tables", "tmp"):
        (half / sub).mkdir(parents=True)
    (half / ".lock").touch()
    assert verify(Store.open(half, create=True)) == []
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="is not empty and is not a store"):
        Store.open(user, create=True)
    assert [p.name for p in user.iterdir()] == ["notes.txt"]


def test_a_failing_ingest_beside_a_good_one_on_a_fresh_store(tmp_path: Path) -> None:
    """Issue 11 point 1: the failing ingest used to remove the store it had created, under
    the good one's feet."""
    from conftest import SAMPLE

    bad = tmp_path / "BROKEN"
    bad.mkdir()
    (bad / "imu_00.csv").write_text("not,a\nprofile's,columns\n")
    (bad / "pro_00.csv").write_text("nor\nthese\n")
    root = tmp_path / "fresh"

    def ingest(*paths: Path) -> subprocess.Popen[bytes]:
        options = ["--profile", "husky-borealtc", "--store", str(root), "--no-progress"]
        return subprocess.Popen(
            [sys.executable, "-m", "terrainlog", "ingest", *map(str, paths), *options],
            env={**os.environ, "PYTHONPATH": str(REPO)},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )

    good, failing = ingest(SAMPLE / "ICE", SAMPLE / "SNOW"), ingest(bad)
    assert failing.wait(timeout=120) == 1
    _out, err = good.communicate(timeout=120)
    assert good.returncode == 0, err.decode()
    store = Store.open(root)
    assert sorted(store.logs_table().column("name").to_pylist()) == ["ICE/11", "SNOW/00"]
    assert verify(store) == []
