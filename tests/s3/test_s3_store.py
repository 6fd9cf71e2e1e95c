"""The store on both kinds of location, a folder and an S3 prefix served by moto on loopback:
create, transactions, a SIGKILL mid-commit and its recovery, the lease that is the S3
store's lock, and `store verify` naming damage done through the S3 API."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pytest
from conftest import SAMPLE, new_bucket
from s3_support import copy_prefix
from store_helpers import REPO, ingest_into

from terrainlog.cli import main
from terrainlog.errors import StoreError
from terrainlog.store import Store, Table
from terrainlog.store.files import BucketPath, Lease, StorePath, store_location
from terrainlog.store.verify import verify, verify_root

WRITER = REPO / "tests" / "store" / "txn_writer.py"
NOTES = pa.schema([pa.field("note_id", pa.string(), nullable=False), pa.field("text", pa.string())])


def object_names(root: StorePath) -> set[str]:
    return {p.parent.name + p.name for p in (root / "objects").rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def s3_template(moto_endpoint: str) -> str:
    """An S3 store with the ICE runs of the sample, ingested once for the module."""
    uri = f"s3://{new_bucket(moto_endpoint)}/template"
    ingest_into(store_location(uri), SAMPLE / "ICE")  # type: ignore[arg-type]
    return uri


@pytest.fixture
def s3_store(s3_template: str, moto_endpoint: str) -> str:
    """A private copy of the template S3 store, in a bucket of its own."""
    uri = f"s3://{new_bucket(moto_endpoint)}/store"
    copy_prefix(s3_template, uri)
    return uri


def test_a_new_store_has_its_marker_and_reopens(store_uri: str) -> None:
    store = Store.open(store_uri, create=True)
    assert Store.exists(store_uri)
    assert (store.root / "terrainlog-store.json").is_file()
    assert Store.open(store_uri).logs_table().num_rows == 0
    assert verify(store) == []


def test_a_transaction_places_objects_and_rows(store_uri: str) -> None:
    store = Store.open(store_uri, create=True)
    notes = Table(store.root / "tables" / "notes", NOTES)
    with store.staging() as folder:
        (folder / "blob").write_bytes(b"some bytes" * 100)
        with store.transaction("a note") as tx:
            sha = tx.place_object(folder / "blob")
            tx.append(notes, [{"note_id": "n1", "text": sha}])
    assert object_names(store.root) == {sha}
    assert store.objects.fetch(sha).read_bytes() == b"some bytes" * 100
    assert notes.read().to_pylist() == [{"note_id": "n1", "text": sha}]
    assert list((store.root / "journal").iterdir()) == []
    with pytest.raises(StoreError, match="there already"), store.transaction("again") as tx:
        tx.append(notes, [{"note_id": "n1", "text": "again"}])
    assert notes.read().num_rows == 1


def test_an_object_is_read_through_a_checked_local_copy(s3_store: str) -> None:
    store = Store.open(s3_store)
    row = store.logs_table().to_pylist()[0]
    path = store.log_object(row)
    assert not isinstance(path, BucketPath) and path.stat().st_size == row["object_bytes"]
    with store.open_log(row) as log:
        assert len(log.read_all()) > 0
    remote = store.objects.path_of(row["object_sha256"])
    assert path.read_bytes() == remote.read_bytes()
    with store.open_log(row, columnar=True) as log:  # builds the (local) columnar cache
        assert len(log.read_all()) > 0
    assert verify(store) == [] and verify(store) == []  # a re-hash leaves the cache valid


@pytest.mark.parametrize(
    "kill_at", [3, *(pytest.param(k, marks=pytest.mark.slow) for k in (1, 2, 4, 5, 6, 0))]
)
def test_a_kill_mid_commit_on_s3_leaves_the_store_as_before_or_after(
    s3_store: str, kill_at: int
) -> None:
    root = store_location(s3_store)
    before = object_names(root)
    proc = subprocess.Popen(
        [sys.executable, str(WRITER), "train", s3_store, str(kill_at)],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stderr=subprocess.PIPE,
    )
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == (0 if kill_at == 0 else -signal.SIGKILL), err.decode()
    store = Store.open(s3_store)  # waits out the dead writer's lease, then recovers
    runs = store.runs.read().column("run_id").to_pylist()
    events = [e for e in store.labels.read().column("event_id").to_pylist() if e[:6] == "model-"]
    if kill_at in (1, 2, 3, 4, 5):  # before the commit point: rolled back
        assert (runs, events, object_names(root)) == ([], [], before)
    else:
        assert runs == ["r1"] and events == ["model-r1-event"]
        assert len(object_names(root) - before) == 2
    assert list((root / "journal").iterdir()) == []
    assert verify(store) == []


def test_a_dead_holders_lease_lapses_and_one_waiter_takes_it(s3_bucket: str) -> None:
    lock = store_location(f"s3://{s3_bucket}/x/.lock")
    assert isinstance(lock, BucketPath)

    def dead_holder(expires_in: float) -> None:  # the lease a killed process left
        body = {"owner": "dead", "what": "a writer", "expires": time.time() + expires_in}
        lock.write_bytes(json.dumps(body).encode())

    dead_holder(60.0)
    waiters = [Lease(lock, f"waiter {i}", ttl_s=30.0) for i in range(4)]
    assert not any(w.try_acquire() for w in waiters)  # held, not yet lapsed
    assert not waiters[0].acquire(wait=0.2)
    dead_holder(-1.0)
    won = [w for w in waiters if w.try_acquire()]
    assert len(won) == 1
    holder = won[0].holder()
    assert holder is not None and holder[0]["owner"] == won[0].owner
    assert not Lease(lock, "late").try_acquire()
    won[0].release()
    assert not lock.is_file()


def test_a_held_lease_is_renewed(s3_bucket: str) -> None:
    lock = store_location(f"s3://{s3_bucket}/.lock")
    assert isinstance(lock, BucketPath)
    holder = Lease(lock, "a long commit", ttl_s=0.6)
    assert holder.try_acquire()
    first = holder.holder()
    assert first is not None
    deadline = time.monotonic() + 60
    while (now := holder.holder()) is not None and now[1] == first[1]:
        assert time.monotonic() < deadline, "the heartbeat never renewed the lease"
        time.sleep(0.1)
    assert now is not None and now[0]["expires"] > first[0]["expires"]
    assert now[0]["owner"] == holder.owner
    # the heartbeat keeps renewing: stop it before asking whether the holder knows the
    # ETag of what is stored, or a renewal may land between the two reads
    holder._stop.set()
    assert holder._beat is not None
    holder._beat.join()
    stored = holder.holder()
    assert stored is not None and stored[0]["owner"] == holder.owner
    assert holder.etag == stored[1]
    holder.release()
    assert Lease(lock, "another writer").acquire(wait=1.0)


def _damage(root: BucketPath, what: str) -> str:
    """Damage an S3 store through the S3 API; the fault code verify must name."""
    store = Store.open(root)
    row = store.logs_table().to_pylist()[0]
    obj = store.objects.path_of(row["object_sha256"])
    assert isinstance(obj, BucketPath)
    log = root / "tables" / "logs" / "_delta_log"
    newest = max((p for p in log.glob("*.json")), key=lambda p: p.name)
    if what == "object-missing":
        obj.unlink()
    elif what == "object-corrupt":
        obj.write_bytes(b"\0" * obj.stat().st_size)
    elif what == "object-orphan":
        (root / "objects" / "sha256" / "ab" / ("c" * 62)).write_bytes(b"nobody's")
    elif what == "table-commit-corrupt":
        newest.write_bytes(b"not json\n")
    elif what == "table-commit-missing":
        newest.unlink()
    elif what == "store-meta-corrupt":
        (root / "terrainlog-store.json").write_bytes(b"{garbled")
    elif what == "journal-corrupt":
        (root / "journal" / "0123.json").write_bytes(b"{half a")
    return what


@pytest.mark.parametrize(
    "what",
    [
        "object-missing",
        "table-commit-corrupt",
        "store-meta-corrupt",
        *(
            pytest.param(what, marks=pytest.mark.slow)
            for what in (
                "object-corrupt",
                "object-orphan",
                "table-commit-missing",
                "journal-corrupt",
            )
        ),
    ],
)
def test_verify_names_damage_done_through_the_s3_api(s3_store: str, what: str) -> None:
    root = store_location(s3_store)
    assert isinstance(root, BucketPath)
    _damage(root, what)
    _store, faults = verify_root(s3_store)
    assert what in {f.code for f in faults}, faults
    assert all(f.path.startswith(s3_store) for f in faults if f.code == what)


def test_store_verify_on_an_s3_store(s3_store: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["store", "verify", "--store", s3_store]) == 0
    assert f"{s3_store}: 0 faults (1 logs" in capsys.readouterr().out
    root = store_location(s3_store)
    assert isinstance(root, BucketPath)
    _damage(root, "object-missing")
    assert main(["store", "verify", "--store", s3_store, "--json"]) == 1
    faults = json.loads(capsys.readouterr().out)["faults"]
    assert [f["code"] for f in faults] == ["object-missing"]
    assert main(["store", "verify", "--store", s3_store]) == 1
    err = capsys.readouterr().err
    assert "FAULT object-missing: objects/sha256/" in err


def test_store_log_on_an_s3_store(s3_store: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["store", "log", "--store", s3_store]) == 0
    assert "logs@0" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("uri", "problem"),
    [
        ("s3://", "not an S3 store location"),
        ("s3://no_such bucket/x", "not an S3 store location"),
        ("gs://bucket/x", "not a store location"),
        ("s3:/bucket/x", "not a store location"),  # a slash short: not a folder named s3:
        ("s3://terrainlog-no-such-bucket/x", "bucket 'terrainlog-no-such-bucket' does not exist"),
    ],
)
def test_a_bad_store_location_is_named(
    moto_endpoint: str, uri: str, problem: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["logs", "--store", uri]) == 1
    err = capsys.readouterr().err
    assert problem in err and uri.split("/", maxsplit=1)[0] in err


def test_an_ingest_into_a_mistyped_uri_makes_no_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    sample = str(SAMPLE / "ICE")
    assert main(["ingest", sample, "--profile", "husky-borealtc", "--store", "s3:/lab/x"]) == 1
    assert "s3:/lab/x: not a store location" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_refused_credentials_are_named(
    s3_store: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # moto's server checks credentials only with its IAM emulation on: a closed port stands
    # in for an endpoint that refuses us, and no credentials at all for missing ones.
    monkeypatch.setenv("AWS_ENDPOINT_URL", "http://127.0.0.1:9")
    monkeypatch.setattr("terrainlog.store.files._CLIENTS", {})
    assert main(["logs", "--store", s3_store]) == 1
    assert "cannot reach http://127.0.0.1:9" in capsys.readouterr().err
