"""Planted journal entries: nothing a file in journal/ says can reach outside the store, roll
back another store's table or delete rows its transaction did not write. Such an entry is
moved to journal/quarantine/ unapplied, every command stops with one error naming it, and
`store verify` names it without applying anything."""

from __future__ import annotations

import json
import shutil
import uuid
from datetime import UTC, datetime
from pathlib import Path

import pytest
from conftest import snapshot
from store_helpers import ingest_into, run_cli

from terrainlog.store import Store, StoreDamageError
from terrainlog.store.verify import verify_root


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("trust-journal") / "store"
    for run in ("ICE", "SNOW"):
        ingest_into(root, SAMPLE / run)
    return root


@pytest.fixture
def pair(template: Path, tmp_path: Path) -> tuple[Path, Path]:
    """Two copies of one store: the one attacked, and another beside it."""
    ours, other = tmp_path / "ours", tmp_path / "other"
    shutil.copytree(template, ours)
    shutil.copytree(template, other)
    return ours, other


def event_ids(root: Path) -> list[str]:
    return sorted(Store.open(root).labels.read().column("event_id").to_pylist())


def plant(root: Path, entry: dict[str, object], name: str | None = None) -> Path:
    txn = str(entry.get("txn") or uuid.uuid4().hex)
    path = root / "journal" / (name or f"{txn}.json")
    path.write_text(json.dumps(entry))
    return path


def assert_one_error(done: object, fragment: str) -> None:
    assert done.returncode == 1, done.stdout + done.stderr  # type: ignore[attr-defined]
    lines = [line for line in done.stderr.splitlines() if line.strip()]  # type: ignore[attr-defined]
    assert len(lines) == 1 and lines[0].startswith("terrainlog: error: "), lines
    assert fragment in lines[0] and "Traceback" not in done.stderr  # type: ignore[attr-defined]


def test_an_entry_naming_paths_outside_the_store_is_quarantined_not_applied(
    pair: tuple[Path, Path], tmp_path: Path
) -> None:
    ours, other = pair
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    other_events = event_ids(other)
    other_files = snapshot(other)
    txn = uuid.uuid4().hex
    entry = {
        "format": 2,
        "txn": txn,
        "description": "planted",
        "placed": ["xx" + str(victim)],
        "appends": [
            {"table": "../other/tables/labels", "key": "event_id", "values": other_events[:100]},
            {"table": "tables/logs", "key": "log_id", "values": ["not-there"]},
        ],
    }
    planted = plant(ours, entry)
    before = snapshot(ours / "tables")
    # verify first: it names the entry and changes nothing (read-only)
    done = run_cli("store", "verify", "--store", str(ours))
    assert done.returncode == 1
    assert f"FAULT journal-invalid: journal/{txn}.json" in done.stderr, done.stderr
    assert planted.exists() and snapshot(ours / "tables") == before
    # a read-only command: one error naming the file, the entry set aside, nothing applied
    assert_one_error(run_cli("logs", "--store", str(ours)), f"journal/{txn}.json")
    assert victim.read_text() == "keep me"
    assert event_ids(other) == other_events and snapshot(other) == other_files
    assert not planted.exists() and (ours / "journal" / "quarantine" / planted.name).is_file()
    assert snapshot(ours / "tables") == before
    # every later command says so too, until a person removes it; verify names it
    assert_one_error(run_cli("logs", "--store", str(ours)), "journal-quarantined")
    _store, faults = verify_root(ours)
    assert [f.code for f in faults] == ["journal-quarantined"]
    (ours / "journal" / "quarantine" / planted.name).unlink()
    assert run_cli("logs", "--store", str(ours)).returncode == 0
    assert verify_root(ours)[1] == []


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"placed": ["../" * 8 + "etc/passwd"]}, "is not a sha256"),
        ({"placed": ["AB" * 32]}, "is not a sha256"),
        ({"appends": [{"table": "/tmp/x/tables/labels", "key": "event_id", "values": []}]}, "/"),
        ({"appends": [{"table": "tables/../../x", "key": "event_id", "values": []}]}, "relative"),
        ({"appends": [{"table": "objects/sha256", "key": "event_id", "values": []}]}, "tables/"),
        ({"appends": [{"table": "tables/labels", "key": "1=1 OR event_id", "values": []}]}, "key"),
        ({"appends": [{"table": "tables/labels", "key": "event_id", "values": [1, 2]}]}, "strings"),
        ({"txn": "0" * 32}, "not the file's name"),
        ({"format": 7}, "format 7"),
    ],
)
def test_entries_the_store_cannot_have_written_are_refused(
    pair: tuple[Path, Path], change: dict[str, object], why: str
) -> None:
    ours, _other = pair
    txn = uuid.uuid4().hex
    entry = {"format": 2, "txn": txn, "description": "planted", "placed": [], "appends": []}
    planted = plant(ours, {**entry, **change}, name=f"{txn}.json")
    store, faults = verify_root(ours)
    assert store is not None and planted.exists()
    (fault,) = [f for f in faults if f.code == "journal-invalid"]
    assert why in fault.message and fault.path == str(planted)
    with pytest.raises(StoreDamageError, match="journal-invalid"):
        Store.open(ours)
    assert not planted.exists()
    assert (ours / "journal" / "quarantine" / planted.name).is_file()


def test_a_well_formed_entry_naming_rows_it_did_not_write_deletes_nothing(
    pair: tuple[Path, Path],
) -> None:
    """The verify case of the issue: existing label ids (30 here) and a last step that never landed.
    Neither verify nor any open rolls them back: no commit of that transaction added them."""
    ours, _other = pair
    events = event_ids(ours)
    assert len(events) > 30
    entry = {
        "format": 2,
        "txn": uuid.uuid4().hex,
        "description": "planted",
        "placed": [],
        "appends": [
            {"table": "tables/labels", "key": "event_id", "values": events[:30]},
            {"table": "tables/logs", "key": "log_id", "values": ["0123456789abcdef"]},
        ],
    }
    planted = plant(ours, entry)
    done = run_cli("store", "verify", "--store", str(ours))
    assert done.returncode == 1 and "FAULT journal-invalid" in done.stderr, done.stderr
    assert f"{len(events)} labels" in done.stdout + done.stderr
    assert "yet no commit of transaction" in done.stderr
    assert planted.exists()
    with pytest.raises(StoreDamageError, match="journal-invalid"):
        Store.open(ours)
    (ours / "journal" / "quarantine" / planted.name).unlink()
    assert event_ids(ours) == events


def test_a_real_transaction_copied_with_a_step_added_is_not_rolled_back(
    pair: tuple[Path, Path],
) -> None:
    """An entry naming a landed transaction's id and rows, with one more step after its last:
    the commits say which step was the last, so the roll-back is refused."""
    ours, _other = pair
    store = Store.open(ours)
    row = store.labels.read().to_pylist()[0]
    with store.transaction("two labels") as tx:
        tx.append(store.labels, [{**row, "event_id": "trust-a"}, {**row, "event_id": "trust-b"}])
    events = event_ids(ours)
    entry = {
        "format": 2,
        "txn": tx.txn,
        "description": "two labels",
        "placed": [],
        "appends": [
            {"table": "tables/labels", "key": "event_id", "values": ["trust-a", "trust-b"]},
            {"table": "tables/logs", "key": "log_id", "values": ["0123456789abcdef"]},
        ],
    }
    plant(ours, entry)
    with pytest.raises(StoreDamageError, match="say its last step landed"):
        Store.open(ours)
    (ours / "journal" / "quarantine" / f"{tx.txn}.json").unlink()
    assert event_ids(ours) == events


def test_a_genuine_unfinished_transaction_still_rolls_back(pair: tuple[Path, Path]) -> None:
    """What a writer killed after its first step leaves: its own tagged rows go."""
    ours, _other = pair
    store = Store.open(ours)
    events = event_ids(ours)
    row = store.labels.read().to_pylist()[0]
    tx = store.transaction("killed")
    tx.append(store.labels, [{**row, "event_id": "killed-1"}])
    journal = ours / "journal" / f"{tx.txn}.json"
    entry = tx._entry([])
    entry["appends"].append({"table": "tables/logs", "key": "log_id", "values": ["0" * 16]})
    journal.write_text(json.dumps(entry))
    store.labels.append([{**row, "event_id": "killed-1"}], "killed", txn=f"{tx.txn}/1/2")
    assert "killed-1" in store.labels.read().column("event_id").to_pylist()  # no open yet
    assert event_ids(ours) == events and not journal.exists()  # the open rolled it back
    assert verify_root(ours)[1] == []


def test_a_table_folder_linked_to_another_store_is_refused(pair: tuple[Path, Path]) -> None:
    ours, other = pair
    (ours / "tables" / "borrowed").symlink_to(other / "tables" / "labels")
    with pytest.raises(StoreDamageError, match="path-outside"):
        Store.open(ours)
    _store, faults = verify_root(ours)
    assert [f.code for f in faults] == ["path-outside"]
    assert "tables/borrowed" in faults[0].path


def test_a_row_naming_an_object_by_a_path_is_refused(pair: tuple[Path, Path]) -> None:
    ours, _other = pair
    store = Store.open(ours)
    with pytest.raises(StoreDamageError, match="path-outside"):
        store.object_path("../../../../etc/passwd", "a planted row's model")
    with pytest.raises(StoreDamageError, match="path-outside"):
        store.objects.remove("xx/" + str(ours / "terrainlog-store.json"))
    assert (ours / "terrainlog-store.json").is_file()


def test_a_planted_entry_is_quarantined_in_a_folder_and_in_a_bucket(store_uri: str) -> None:
    """The same on S3: the entry is copied to journal/quarantine/ and removed, never
    applied; the head seal is kept there too."""
    from terrainlog.store.files import store_location

    root = store_location(store_uri)
    store = Store.open(root, create=True)
    row = {"event_id": "e1", "segment_id": "s1", "label": "ice", "author": "a"}
    row |= {"time": datetime.now(UTC), "origin": "human"}
    row |= {"confidence": None, "note": None, "attributes": None}
    with store.transaction("one label") as tx:
        tx.append(store.labels, [row])
    assert (root / "tables" / "labels" / "_terrainlog_seal").is_file()
    txn = uuid.uuid4().hex
    entry = {"format": 2, "txn": txn, "description": "planted", "placed": ["xx/etc/passwd"]}
    entry["appends"] = [{"table": "tables/labels", "key": "event_id", "values": ["e1"]}]
    (root / "journal" / f"{txn}.json").write_text(json.dumps(entry))
    codes = {f.code for f in verify_root(root)[1]}  # (the label is of no segment: an orphan)
    assert codes == {"journal-invalid", "writer-leftover", "label-orphan"}
    with pytest.raises(StoreDamageError, match="journal-invalid"):
        Store.open(root)
    assert not (root / "journal" / f"{txn}.json").is_file()
    assert (root / "journal" / "quarantine" / f"{txn}.json").is_file()
    assert {f.code for f in verify_root(root)[1]} == {"journal-quarantined", "label-orphan"}
    assert Store(root).labels.read().column("event_id").to_pylist() == ["e1"]
