"""Ingest, labels, datasets, the label UI's claims and the retrain lock on both kinds of
store, a folder and an S3 prefix served by moto on loopback: the same commands give the
same rows."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLE, ingest_cli, new_bucket
from s3_support import copy_prefix

from terrainlog.cli import main
from terrainlog.datasets.load import load_dataset
from terrainlog.label_ui.claims import ClaimBook
from terrainlog.labels import LabelEvent, append_events, read_events
from terrainlog.retrain import RetrainBusyError
from terrainlog.retrain.lock import retrain_lock
from terrainlog.store import Store
from terrainlog.store.files import BucketPath, store_location
from terrainlog.store.verify import verify

LABEL_WRITER = Path(__file__).parents[1] / "labels" / "label_writer.py"
VOLATILE = {"ingested_at"}  # when the row was made


@pytest.fixture(scope="module")
def sample_stores(moto_endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    """The bundled BorealTC sample ingested through the CLI into a folder and into a bucket."""
    folder = str(tmp_path_factory.mktemp("kinds") / "store")
    bucket = f"s3://{new_bucket(moto_endpoint)}/lab/store"
    for store in (folder, bucket):
        assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", store) == 0
    return folder, bucket


@pytest.fixture
def s3_sample(sample_stores: tuple[str, str], moto_endpoint: str) -> str:
    """A private copy of the S3 sample store."""
    uri = f"s3://{new_bucket(moto_endpoint)}/store"
    copy_prefix(sample_stores[1], uri)
    return uri


def _rows(store: Store) -> list[dict[str, object]]:
    rows = store.logs_table().to_pylist()
    return sorted(({k: v for k, v in r.items() if k not in VOLATILE} for r in rows), key=str)


def _source_objects(store: Store) -> set[str]:
    logs = store.logs_table().to_pylist()
    return {f["sha256"] for r in logs for f in r["source_files"]}


def test_an_ingest_through_the_cli_gives_the_same_store_on_both_kinds(
    sample_stores: tuple[str, str],
) -> None:
    folder, bucket = (Store.open(s) for s in sample_stores)
    assert len(_rows(folder)) == 6 and _rows(folder) == _rows(bucket)
    stored = {p.parent.name + p.name for p in (bucket.root / "objects").rglob("*")}
    assert _source_objects(bucket) <= stored and _source_objects(folder) == _source_objects(bucket)
    assert len(stored) == len(_source_objects(bucket)) + 6  # and one normalised file per log
    for table in ("segments", "labels"):
        ours, theirs = (getattr(s, table).read() for s in (folder, bucket))
        key = ours.column_names[0]
        drop = [c for c in ("time",) if c in ours.column_names]
        assert (
            ours.drop(drop).sort_by(key).to_pylist() == theirs.drop(drop).sort_by(key).to_pylist()
        )
    row = {r["name"]: r for r in bucket.logs_table().to_pylist()}["ICE/11"]
    local = {r["name"]: r for r in folder.logs_table().to_pylist()}["ICE/11"]
    with folder.open_log(local) as a, bucket.open_log(row) as b:
        for channel, samples in a.read_all().items():
            other = b.read_all()[channel]
            assert np.array_equal(samples.values, other.values, equal_nan=True)
    assert verify(folder) == [] and verify(bucket) == []


def test_ingesting_the_same_logs_again_changes_nothing_on_s3(
    s3_sample: str, capsys: pytest.CaptureFixture[str]
) -> None:
    before = Store.open(s3_sample).logs.version()
    assert ingest_cli(str(SAMPLE / "ICE"), "--profile", "husky-borealtc", "--store", s3_sample) == 0
    assert "0 ingested, 1 unchanged" in capsys.readouterr().out
    assert Store.open(s3_sample).logs.version() == before


@pytest.mark.slow
def test_labels_from_two_concurrent_writers_all_land_on_s3(s3_sample: str) -> None:
    procs = [
        subprocess.Popen(
            [sys.executable, str(LABEL_WRITER), s3_sample, name, "5"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])},
        )
        for name in ("w0", "w1")
    ]
    for proc in procs:
        assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()
    outputs = [proc.communicate(timeout=300)[0] for proc in procs]
    assert [p.returncode for p in procs] == [0, 0]
    reported = {line.split()[1] for out in outputs for line in out.splitlines()}
    events = read_events(Store.open(s3_sample)).to_pylist()
    human = Counter(e["event_id"] for e in events if e["origin"] == "human")
    assert len(reported) == 10 and set(human) == reported and max(human.values()) == 1


def test_labels_appended_on_s3_read_back(s3_sample: str) -> None:
    store = Store.open(s3_sample)
    segment = store.segments_table().column("segment_id")[0].as_py()
    done = append_events(store, [LabelEvent(segment_id=segment, label="snow", author="ann")])
    events = {e["event_id"]: e for e in read_events(Store.open(s3_sample)).to_pylist()}
    assert events[done.event_ids[0]]["label"] == "snow"
    assert verify(Store.open(s3_sample), deep=False) == []


def test_a_dataset_is_the_same_on_both_kinds(
    sample_stores: tuple[str, str],
    s3_sample: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder = tmp_path / "store"
    import shutil

    shutil.copytree(sample_stores[0], folder)
    for store in (str(folder), s3_sample):
        assert main(["dataset", "create", "ice-vs", "--segments", "window", "--store", store]) == 0
        assert main(["dataset", "show", "ice-vs@1", "--store", store]) == 0
    out = capsys.readouterr().out
    assert out.count("ice-vs@1") >= 2
    ours, theirs = (load_dataset(Store.open(s), "ice-vs@1") for s in (str(folder), s3_sample))
    assert len(ours) > 0 and list(ours.labels) == list(theirs.labels)
    assert np.array_equal(ours.X, theirs.X, equal_nan=True)


def test_the_claim_book_on_s3_is_shared_and_one_racer_wins(s3_bucket: str) -> None:
    root = store_location(f"s3://{s3_bucket}/store")
    one, two = ClaimBook(root), ClaimBook(root, lease_s=0.5)
    assert one.take("s1", "one/1", "ann") is not None
    assert two.take("s1", "two/7", "bob") is None
    assert set(two.others("two/7")) == {"s1"} and not one.others("one/1")
    two.release("s1", "two/7")  # not its claim: stays
    one.release("s1", "one/1", settle_s=0)
    assert two.take("s1", "two/7", "bob") is not None
    books = [ClaimBook(root) for _ in range(6)]
    won: list[int] = []
    start = threading.Barrier(len(books))

    def race(i: int) -> None:
        start.wait()
        if books[i].take("s2", f"server{i}/1", "x") is not None:
            won.append(i)

    threads = [threading.Thread(target=race, args=(i,)) for i in range(len(books))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(won) == 1
    holder = one.holder_of("s2")
    assert holder is not None and holder.holder == f"server{won[0]}/1"
    assert isinstance(root, BucketPath) and (root / "ui" / "claims" / "s2.json").is_file()
    import time

    time.sleep(0.6)
    assert two.sweep() == 1  # two's lapsed claim on s1 goes; s2 is still held


def test_the_retrain_lock_on_s3_names_its_holder(s3_bucket: str) -> None:
    root = store_location(f"s3://{s3_bucket}/store")
    with retrain_lock(root, "retrain nightly"):
        with pytest.raises(RetrainBusyError, match="retrain nightly"):
            with retrain_lock(root, "models promote x", wait=0.2):
                pass
    with retrain_lock(root, "models promote x"):
        pass


@pytest.mark.slow
def test_a_retrain_on_s3_promotes_and_reports_locally(
    moto_endpoint: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).parents[1] / "retrain"))
    from retrain_helpers import GOOD, write_config, write_source

    from terrainlog.retrain import RetrainTables, load_config, retrain

    uri = f"s3://{new_bucket(moto_endpoint)}/store"
    source = write_source(tmp_path / "src")
    assert ingest_cli(str(source), "--profile", "husky-borealtc", "--store", uri) == 0
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    out = retrain(Store.open(uri), load_config(config)).as_json()
    assert out["did_work"] and out["decision"] == "first"
    event = RetrainTables(Store.open(uri)).current("terrain")
    assert event is not None and event.run_id == out["current_run"]
    assert (Path(out["report"]) / "report.md").is_file()  # a local folder of the cache
    assert str(Store.open(uri).local_root) in out["report"]
    again = retrain(Store.open(uri), load_config(config)).as_json()
    assert not again["did_work"]
    assert verify(Store.open(uri)) == []


def test_the_taxonomy_of_an_s3_store_is_extended_and_listed_through_the_cli(
    s3_sample: str, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    add = ["labels", "taxonomy", "--store", s3_sample, "add", "lava", "--class", "granular"]
    assert main(add) == 0
    assert main(["labels", "taxonomy", "--store", s3_sample, "list"]) == 0
    listed = capsys.readouterr().out
    assert "lava" in listed
    assert main(["labels", "taxonomy", "--store", s3_sample.rstrip("/") + "-none", "list"]) == 1
