"""Head marks against the commits: a newest commit deleted and the mark moved back with it (a
silent rollback), a junk mark or seal, a replaced commit, each named by `store verify` and
refused by every reader; and a table's first commit being written is not damage: a reader
polling it while another process writes never raises."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from store_helpers import REPO, ingest_into, run_cli

from terrainlog.store import Store, StoreDamageError
from terrainlog.store.damage import scan_table
from terrainlog.store.verify import verify_root


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("trust-heads") / "store"
    for run in ("ICE", "SNOW", "MIXED"):
        ingest_into(root, SAMPLE / run)
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    shutil.copytree(template, tmp_path / "store")
    return tmp_path / "store"


def labels(root: Path) -> Path:
    return root / "tables" / "labels"


def commit(root: Path, version: int) -> Path:
    return labels(root) / "_delta_log" / f"{version:020d}.json"


def codes(root: Path) -> list[str]:
    return sorted({f.code for f in verify_root(root)[1]})


def test_a_silent_rollback_is_named(root: Path) -> None:
    """The newest labels commit deleted and its number minus one written into the mark: the
    seal still names the lost version, so the loss is a fault, not an older table."""
    events = Store.open(root).labels.read().num_rows
    commit(root, 2).unlink()
    (labels(root) / "_terrainlog_head").write_text("1\n")
    with pytest.raises(StoreDamageError, match="yet version 2 was committed"):
        Store.open(root)
    assert codes(root) == ["table-commit-missing"]
    done = run_cli("labels", "list", "--store", str(root))
    assert done.returncode == 1 and "table-commit-missing" in done.stderr
    assert "Traceback" not in done.stderr
    done = run_cli("store", "verify", "--store", str(root))
    assert done.returncode == 1 and "moved back" in done.stderr, done.stderr
    assert events > 0


@pytest.mark.parametrize("junk", ["garbage\n", "-3\n", "2 3\n", "", "9" * 30])
def test_a_junk_head_mark_is_named(root: Path, junk: str) -> None:
    (labels(root) / "_terrainlog_head").write_text(junk)
    assert codes(root) == ["table-head-corrupt"]
    with pytest.raises(StoreDamageError, match="table-head-corrupt"):
        Store.open(root)


@pytest.mark.parametrize("junk", ['{"version": "two"}', "not json", '{"version": 2}'])
def test_a_junk_seal_is_named(root: Path, junk: str) -> None:
    (labels(root) / "_terrainlog_seal").write_text(junk)
    assert codes(root) == ["table-head-corrupt"]


def test_a_head_mark_linked_to_a_fifo_is_refused_not_waited_on(root: Path) -> None:
    fifo = root.parent / "fifo"
    os.mkfifo(fifo)
    mark = labels(root) / "_terrainlog_head"
    mark.unlink()
    mark.symlink_to(fifo)
    assert codes(root) == ["table-head-corrupt"]  # (reading the FIFO would block forever)


def test_a_replaced_newest_commit_is_named(root: Path) -> None:
    """A commit file rewritten with other, well-formed actions: the seal's sha256 differs."""
    path = commit(root, 2)
    path.chmod(0o644)
    lines = path.read_text().splitlines()
    info = json.loads(lines[0])
    info["commitInfo"]["terrainlog.operation"] = "something else"
    path.write_text("\n".join([json.dumps(info), *lines[1:]]) + "\n")
    assert codes(root) == ["table-head-mismatch"]
    with pytest.raises(StoreDamageError, match="table-head-mismatch"):
        Store.open(root)


def test_the_seal_follows_every_commit(root: Path) -> None:
    store = Store.open(root)
    row = store.labels.read().to_pylist()[0]
    version = store.labels.append([{**row, "event_id": "sealed"}], "one more")
    seal = json.loads((labels(root) / "_terrainlog_seal").read_text())
    assert seal["version"] == version == 3
    assert (labels(root) / "_terrainlog_head").read_text() == "3\n"
    assert verify_root(root)[1] == []


POLLED_WRITER = """
import sys
from pathlib import Path
import pyarrow as pa
from terrainlog.store.tables import Table

root = Path(sys.argv[1])
schema = pa.schema([pa.field("k", pa.string(), nullable=False), pa.field("v", pa.string())])
rows = [{"k": str(i), "v": "x" * 200} for i in range(2000)]
for n in range(int(sys.argv[2])):
    table = Table(root / "tables" / f"polled_{n}", schema)
    table.append(rows, "first commit")
    table.append([{"k": "more", "v": "y"}], "second commit")
"""


def test_a_reader_polling_tables_whose_first_commits_are_written_never_raises(
    tmp_path: Path,
) -> None:
    """Delta writes a commit's data files before the commit: a reader that looks in between
    sees data files and no log. That is a write in flight, not damage (issue 24, item 7)."""
    root = tmp_path / "store"
    Store.open(root, create=True)
    writer = subprocess.Popen(
        [sys.executable, "-c", POLLED_WRITER, str(root), "25"],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stderr=subprocess.PIPE,
    )
    polls = seen_in_flight = 0
    deadline = time.monotonic() + 120
    while writer.poll() is None and time.monotonic() < deadline:
        store = Store.open(root)  # never raises
        for table in store.table_paths():
            log = table / "_delta_log"
            if not any(log.glob("*.json")) if log.is_dir() else True:
                seen_in_flight += bool(list(table.glob("*.parquet")))
            assert scan_table(table).faults == []
        polls += 1
    _out, err = writer.communicate(timeout=60)
    assert writer.returncode == 0, err
    assert polls > 10
    assert verify_root(root)[1] == []
    print(f"{polls} polls, {seen_in_flight} saw a first commit in flight")


TRANSACTIONS = """
import sys
from datetime import UTC, datetime
from pathlib import Path
from terrainlog.store import Store

store = Store.open(Path(sys.argv[1]))
for n in range(int(sys.argv[2])):
    row = {"event_id": f"t{n}", "segment_id": "s", "label": "ice", "author": "a",
           "time": datetime.now(UTC), "origin": "human", "confidence": None, "note": None,
           "attributes": None}
    with store.transaction(f"label {n}") as tx:
        tx.append(store.labels, [row])
"""


def test_a_reader_polling_while_transactions_come_and_go_never_raises(tmp_path: Path) -> None:
    """A journal entry listed by a reader and removed by its writer before the reader reads
    it is a transaction that finished, not a corrupt entry."""
    root = tmp_path / "store"
    Store.open(root, create=True)
    writer = subprocess.Popen(
        [sys.executable, "-c", TRANSACTIONS, str(root), "40"],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stderr=subprocess.PIPE,
    )
    polls = 0
    deadline = time.monotonic() + 120
    while writer.poll() is None and time.monotonic() < deadline:
        Store.open(root).labels.read()  # never raises
        polls += 1
    _out, err = writer.communicate(timeout=60)
    assert writer.returncode == 0, err
    assert polls > 5
    assert Store.open(root).labels.read().num_rows == 40


def _first_write_in_flight(root: Path, age_s: float) -> Path:
    """A labels table caught as Delta leaves it mid-way through its first commit: a data
    file written, no log yet (`age_s` old)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = root / "tables" / "labels"
    table.mkdir(parents=True)
    data = table / "part-00000-in-flight-c000.snappy.parquet"
    pq.write_table(pa.table({"event_id": ["e1"]}), data)
    then = time.time() - age_s
    os.utime(data, (then, then))
    return data


def test_a_first_commit_caught_between_its_data_file_and_its_log_is_not_damage(
    tmp_path: Path,
) -> None:
    """Deterministically the moment item 7 of issue 24 met by chance: opening the store and
    verifying it while the table's first data file exists without its commit."""
    root = tmp_path / "store"
    Store.open(root, create=True)
    _first_write_in_flight(root, age_s=1.0)
    Store.open(root)  # the reader goes on: raised table-commit-missing before
    assert codes(root) == []


def test_a_first_commit_whose_writer_died_long_ago_is_named(tmp_path: Path) -> None:
    root = tmp_path / "store"
    Store.open(root, create=True)
    _first_write_in_flight(root, age_s=3600.0)
    assert codes(root) == ["table-commit-missing"]
