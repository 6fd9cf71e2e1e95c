"""Each kind of damage to a store is a named fault in `store verify` and one clear error,
naming the file, from every other command (never a traceback, never fewer rows with exit 0)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pytest
from store_helpers import REPO, ingest_into

from terrainlog.store import Store, StoreDamageError
from terrainlog.store.verify import verify, verify_root

Damage = Callable[[Path], str]  # damages the store, returns a fragment of the file's path


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three logs in three ingests: every table has versions 0, 1 and 2."""
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("damage") / "store"
    for run in ("ICE", "SNOW", "MIXED"):
        ingest_into(root, SAMPLE / run)
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "store"
    shutil.copytree(template, copy)
    return copy


def commit(root: Path, table: str, version: int) -> Path:
    return root / "tables" / table / "_delta_log" / f"{version:020d}.json"


def writable(path: Path) -> Path:
    path.chmod(0o644)
    return path


def empty_commit(root: Path) -> str:
    commit(root, "labels", 2).write_text("")
    return "labels/_delta_log/00000000000000000002.json"


def junk_commit(root: Path) -> str:
    commit(root, "segments", 1).write_text("this is not json\n")
    return "segments/_delta_log/00000000000000000001.json"


def truncated_commit(root: Path) -> str:
    path = commit(root, "labels", 1)
    path.write_bytes(path.read_bytes()[:150])
    return "labels/_delta_log/00000000000000000001.json"


def middle_commit_deleted(root: Path) -> str:
    commit(root, "segments", 1).unlink()
    return "segments/_delta_log/00000000000000000001.json"


def newest_commit_deleted(root: Path) -> str:
    commit(root, "logs", 2).unlink()
    return "logs/_delta_log/00000000000000000002.json"


def log_folder_deleted(root: Path) -> str:
    shutil.rmtree(root / "tables" / "segments" / "_delta_log")
    return "segments/_delta_log"


def data_file(root: Path, table: str) -> Path:
    return sorted((root / "tables" / table).glob("*.parquet"))[-1]


def parquet_deleted(root: Path) -> str:
    path = data_file(root, "labels")
    path.unlink()
    return f"labels/{path.name}"


def parquet_truncated(root: Path) -> str:
    path = data_file(root, "logs")
    path.write_bytes(path.read_bytes()[:100])
    return f"logs/{path.name}"


def journal_corrupt(root: Path) -> str:
    (root / "journal" / "0123abcd.json").write_text('{"placed": ["ab')
    return "journal/0123abcd.json"


def marker_corrupt(root: Path) -> str:
    (root / "terrainlog-store.json").write_text("{format: one")
    return "terrainlog-store.json"


TABLE_DAMAGE: list[tuple[Damage, str]] = [
    (empty_commit, "table-commit-corrupt"),
    (junk_commit, "table-commit-corrupt"),
    (truncated_commit, "table-commit-corrupt"),
    (middle_commit_deleted, "table-commit-missing"),
    (newest_commit_deleted, "table-commit-missing"),
    (log_folder_deleted, "table-commit-missing"),
    (parquet_deleted, "table-file-missing"),
    (parquet_truncated, "table-file-corrupt"),
    (journal_corrupt, "journal-corrupt"),
    (marker_corrupt, "store-meta-corrupt"),
]


def cli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "terrainlog", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        cwd=REPO,
    )


def finish(proc: subprocess.Popen[str]) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err


def assert_clear_error(result: tuple[int, str, str], fragment: str) -> None:
    code, out, err = result
    assert code == 1, (out, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("terrainlog: error: "), err
    assert fragment in lines[0] and "terrainlog store verify" in lines[0], err


@pytest.mark.parametrize(
    ("damage", "code"), TABLE_DAMAGE, ids=[d.__name__ for d, _ in TABLE_DAMAGE]
)
def test_damage_is_a_named_fault_and_one_clear_error(root: Path, damage: Damage, code: str) -> None:
    fragment = damage(root)
    command = ["labels", "list"] if "labels" in fragment else ["logs"]
    procs = [cli(*command, "--store", str(root)), cli("store", "verify", "--store", str(root))]
    used, checked = (finish(p) for p in procs)
    assert_clear_error(used, fragment)
    vcode, _out, verr = checked
    assert vcode == 1 and "Traceback" not in verr
    assert any(
        line.startswith(f"FAULT {code}: ") and fragment in line for line in verr.splitlines()
    ), verr
    _store, faults = verify_root(root)
    assert any(f.code == code and fragment in f.path for f in faults), faults
    with pytest.raises(StoreDamageError, match=fragment.replace(".", r"\.")):
        Store.open(root)


def test_a_lost_commit_is_noticed_even_though_deltalake_reads_the_rest(root: Path) -> None:
    from deltalake import DeltaTable

    newest_commit_deleted(root)
    # deltalake itself reads the older table without a word: two logs instead of three.
    logs = DeltaTable(str(root / "tables" / "logs"))
    assert logs.to_pyarrow_table(engine="datafusion").num_rows == 2
    with pytest.raises(StoreDamageError, match=r"the log ends at version 1, yet version 2"):
        Store.open(root).logs_table()


def test_damage_leaves_the_store_as_it_was(root: Path) -> None:
    from conftest import snapshot

    empty_commit(root)
    before = snapshot(root)
    assert_clear_error(finish(cli("logs", "--store", str(root))), "labels/_delta_log")
    assert snapshot(root) == before


def log_rows(root: Path) -> list[dict[str, object]]:
    return sorted(Store.open(root).logs_table().to_pylist(), key=lambda r: str(r["name"]))


def test_a_deleted_object(root: Path) -> None:
    store = Store.open(root)
    row = log_rows(root)[0]
    path = writable(store.objects.path_of(str(row["object_sha256"])))
    path.unlink()
    with pytest.raises(StoreDamageError, match="object-missing") as caught:
        store.open_log(row)
    assert str(path) in str(caught.value) and "store verify" in str(caught.value)
    _store, faults = verify_root(root)
    assert [f.code for f in faults] == ["object-missing"]


def test_swapped_objects_are_refused_not_read(root: Path) -> None:
    store = Store.open(root)
    first, second = log_rows(root)[:2]
    a = writable(store.objects.path_of(str(first["object_sha256"])))
    b = writable(store.objects.path_of(str(second["object_sha256"])))
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    for row, path in ((first, a), (second, b)):
        with pytest.raises(StoreDamageError, match="object-mismatch") as caught:
            store.open_log(row)
        assert str(path) in str(caught.value)
    _store, faults = verify_root(root, deep=False)
    assert {f.code for f in faults} == {"object-mismatch"}  # the sizes differ
    _store, faults = verify_root(root)
    assert {f.code for f in faults} == {"object-mismatch"}


def test_an_object_of_the_right_size_holding_another_log(root: Path) -> None:
    """Same size, other log id: the cheap header check catches what the size cannot."""
    from mcap.reader import make_reader

    store = Store.open(root)
    row = log_rows(root)[0]
    path = writable(store.objects.path_of(str(row["object_sha256"])))
    data = path.read_bytes()
    log_id = str(row["log_id"]).encode()
    assert data.count(log_id) >= 1
    path.write_bytes(data.replace(log_id, b"f" * len(log_id)))
    with path.open("rb") as f:  # still a readable MCAP file (CRCs of metadata aside)
        assert make_reader(f).get_summary() is not None
    with pytest.raises(StoreDamageError, match="object-mismatch|object-corrupt"):
        store.open_log(row)
    _store, faults = verify_root(root)
    assert {"object-corrupt"} <= {f.code for f in faults}


def test_corrupt_journal_is_reported_by_verify_not_recovered(root: Path) -> None:
    fragment = journal_corrupt(root)
    store, faults = verify_root(root)
    assert store is not None
    assert {f.code for f in faults} == {"journal-corrupt", "writer-leftover"}
    assert (root / fragment).exists()  # left for a person to look at


def test_a_whole_store_has_no_fault_and_its_head_marks(root: Path) -> None:
    _store, faults = verify_root(root)
    assert faults == []
    for table in ("logs", "segments", "labels"):
        mark = root / "tables" / table / "_terrainlog_head"
        assert mark.read_text().strip() == "2"
    assert json.loads((root / "terrainlog-store.json").read_text()) == {"format": 1}


def test_a_writer_outside_table_append_moves_the_head_with_note_head(root: Path) -> None:
    from deltalake import write_deltalake

    store = Store.open(root)
    row = store.labels.read().slice(0, 1).to_pylist()[0]
    write_deltalake(
        str(store.labels.path),
        pa.Table.from_pylist([{**row, "event_id": "direct"}], schema=store.labels.schema),
        mode="append",
    )
    store.labels.note_head()
    commit(root, "labels", 3).unlink()
    with pytest.raises(StoreDamageError, match="ends at version 2, yet version 3"):
        Store.open(root)


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plain Delta table of 102 one-row commits: deltalake checkpoints it at version 99."""
    from deltalake import write_deltalake

    path = tmp_path_factory.mktemp("checkpointed") / "t"
    for i in range(102):
        write_deltalake(str(path), pa.table({"n": [i]}), mode="append")
    assert (path / "_delta_log" / f"{99:020d}.checkpoint.parquet").is_file()
    return path


def test_checkpoints_cheap_and_deep(checkpointed: Path, tmp_path: Path) -> None:
    from terrainlog.store.damage import scan_table

    table = tmp_path / "t"
    shutil.copytree(checkpointed, table)
    assert scan_table(table).faults == [] and scan_table(table, deep=True).faults == []
    assert len(scan_table(table).live) == 102
    # A commit before the checkpoint: the newest version still reads (from the checkpoint),
    # so the cheap check passes; verify's deep one reads every version and names it.
    (table / "_delta_log" / f"{50:020d}.json").write_text("")
    assert scan_table(table).faults == []
    (fault,) = scan_table(table, deep=True).faults
    assert fault.code == "table-commit-corrupt" and fault.path.endswith(f"{50:020d}.json")
    checkpoint = table / "_delta_log" / f"{99:020d}.checkpoint.parquet"
    checkpoint.write_bytes(b"PAR1 not really")
    assert [f.code for f in scan_table(table).faults] == ["table-checkpoint-corrupt"]


def test_show_of_a_deleted_object_is_one_clear_error(root: Path) -> None:
    store = Store.open(root)
    row = log_rows(root)[0]
    path = writable(store.objects.path_of(str(row["object_sha256"])))
    path.unlink()
    code, _out, err = finish(cli("show", str(row["log_id"]), "--store", str(root)))
    assert code == 1 and "Traceback" not in err
    (line,) = [line for line in err.splitlines() if line.strip()]
    assert line.startswith("terrainlog: error: ") and str(path) in line


@pytest.mark.parametrize(
    "command",
    [
        ["show", "{log_id}"],
        ["segment", "--kind", "window", "--param", "length_s=1.0"],
        ["dataset", "create", "w", "--segments", "window", "--channels", "wheels", "--folds", "2"],
    ],
)
def test_swapped_objects_stop_every_reader_with_one_error(root: Path, command: list[str]) -> None:
    """No command reads another log's data under this log's name and exits 0."""
    store = Store.open(root)
    first, second = log_rows(root)[:2]
    a = writable(store.objects.path_of(str(first["object_sha256"])))
    b = writable(store.objects.path_of(str(second["object_sha256"])))
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    argv = [word.format(log_id=first["log_id"]) for word in command]
    code, _out, err = finish(cli(*argv, "--store", str(root)))
    assert code == 1 and "Traceback" not in err
    assert "object-mismatch" in err and (str(a) in err or str(b) in err)


def test_a_log_gone_with_its_head_mark_still_leaves_its_data_files(root: Path) -> None:
    from terrainlog.store.damage import scan_table

    table = root / "tables" / "segments"
    shutil.rmtree(table / "_delta_log")
    (table / "_terrainlog_head").unlink()
    (table / "_terrainlog_seal").unlink()
    # the copy keeps the module template's times, which a slow run ages past IN_FLIGHT_S:
    # written just now, then
    now = time.time()
    for data in table.glob("*.parquet"):
        os.utime(data, (now, now))
    assert scan_table(table).faults == []  # young data files without a log: a write in flight
    for data in table.glob("*.parquet"):  # an hour later they are a log that is gone
        os.utime(data, (now - 3600, now - 3600))
    (fault,) = scan_table(table).faults
    assert fault.code == "table-commit-missing" and "3 data files remain" in fault


def test_missing_store_folders_are_not_a_crash(root: Path) -> None:
    shutil.rmtree(root / "journal")
    shutil.rmtree(root / "tmp")
    store = Store.open(root)
    assert verify(store) == []
    with store.transaction("after") as tx:
        tx.append(store.labels, [{**store.labels.read().to_pylist()[0], "event_id": "new"}])
    assert "new" in store.labels.read().column("event_id").to_pylist()


def test_verify_reports_damage_that_recovery_would_meet(root: Path) -> None:
    # A dead ingest's journal (its rows never landed) and a damaged segments log: recovery
    # cannot roll back, verify still lists both.
    entry = {"log_ids": ["0123456789abcdef"], "placed": []}
    (root / "journal" / "dead.json").write_text(json.dumps(entry))
    junk_commit(root)
    _store, faults = verify_root(root)
    assert {f.code for f in faults} == {"table-commit-corrupt", "writer-leftover"}
    assert (root / "journal" / "dead.json").exists()


def test_verify_json_names_code_path_and_message(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.cli import main

    empty_commit(root)
    assert main(["store", "verify", "--json", "--store", str(root)]) == 1
    (fault,) = json.loads(capsys.readouterr().out)["faults"]
    assert fault["code"] == "table-commit-corrupt"
    assert fault["path"] == str(commit(root, "labels", 2))
    assert "empty" in fault["message"]
    assert main(["store", "verify", "--json", "--store", str(root / "nowhere")]) == 1
    assert "not a terrainlog store" in capsys.readouterr().err
