"""Log metadata (`meta.NAME`) in dataset filters and splits: leave-one-user-out."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest
from dataset_helpers import dataset_cli, sample_store
from deltalake import DeltaTable, write_deltalake

from terrainlog.datasets import Catalog, DatasetError, DatasetSpec, create_dataset, load_dataset
from terrainlog.datasets.describe import describe
from terrainlog.store import Store

# The six runs of the sample, each recorded by one of three users.
USERS = {
    "ASPHALT/02": "alice",
    "FLOORING/01": "alice",
    "ICE/11": "bob",
    "SANDY_LOAM/00": "bob",
    "SNOW/00": "carol",
    "MIXED/00": "carol",
}


def set_log_meta(root: Path, meta: dict[str, dict[str, str] | None]) -> None:
    """Rewrite the logs table with `meta[name]` as each log's metadata (None: none), as an
    ingest with user groups in its file patterns would have recorded it."""
    store = Store.open(root)
    rows = store.logs.read().to_pylist()
    for row in rows:
        row["meta"] = meta.get(row["name"])
    table = pa.Table.from_pylist(rows, schema=store.logs.schema)
    write_deltalake(str(store.logs.path), table, mode="overwrite")


@pytest.fixture(scope="module")
def users_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = sample_store(tmp_path_factory.mktemp("meta"))
    set_log_meta(root, {name: {"user": user, "trial": "1"} for name, user in USERS.items()})
    return root


def test_leave_one_user_out(users_root: Path) -> None:
    store = Store.open(users_root)
    spec = DatasetSpec(kind="window", split_by="meta.user", folds=3)
    version = create_dataset(store, "by-user", spec).version
    data = load_dataset(store, version.ref)
    names = data.segments.column("log_name").to_pylist()
    user_of_segment = [USERS[n] for n in names]
    assert sorted(set(data.groups.tolist())) == ["alice", "bob", "carol"]
    assert data.groups.tolist() == user_of_segment
    fold_users: dict[int, set[str]] = {}
    for fold, user in zip(data.folds.tolist(), user_of_segment, strict=True):
        fold_users.setdefault(fold, set()).add(user)
    assert sorted(len(u) for u in fold_users.values()) == [1, 1, 1]  # one user per fold
    recorded = {g.group: g.fold for g in version.group_folds or ()}
    assert recorded == {next(iter(u)): f for f, u in fold_users.items()}


def test_the_fold_table_shows_the_users(users_root: Path) -> None:
    store = Store.open(users_root)
    spec = DatasetSpec(kind="window", split_by="meta.user", folds=3)
    version = create_dataset(store, "by-user", spec).version
    lines = describe(version)
    assert any(line.strip().startswith("split      by meta.user, 3 folds") for line in lines)
    start = lines.index("users by fold (segments)")
    rows = lines[start + 2 : start + 5]  # after the table's head
    data = load_dataset(store, version.ref)
    for row in rows:
        fold, shown = row.split(maxsplit=1)
        in_fold = data.folds == int(fold)
        (user,) = set(data.groups[in_fold].tolist())
        assert shown == f"{user} ({int(in_fold.sum())})"


def test_runs_are_named_in_the_fold_table(users_root: Path) -> None:
    version = create_dataset(
        Store.open(users_root), "by-run", DatasetSpec(kind="window", folds=2)
    ).version
    lines = describe(version)
    start = lines.index("runs by fold (segments)")
    listed = " ".join(lines[start + 2 : start + 4])
    assert all(f"{name} (" in listed for name in USERS)
    first = (version.group_folds or ())[0]
    assert version.group_name(first.group) == first.name


@pytest.mark.parametrize(
    ("text", "users"),
    [
        ("meta.user == alice", {"alice"}),
        ("meta.user in {alice, carol}", {"alice", "carol"}),
        ("meta.user != bob", {"alice", "carol"}),
        ("meta.trial == 1", {"alice", "bob", "carol"}),
    ],
)
def test_meta_filters(users_root: Path, text: str, users: set[str]) -> None:
    store = Store.open(users_root)
    spec = DatasetSpec(kind="window", filters=(text,), split_by="meta.user", folds=1)
    version = create_dataset(store, "filtered", spec).version
    data = load_dataset(store, version.ref)
    assert set(data.groups.tolist()) == users
    assert version.spec.filters == (text,)  # the canonical text


def test_a_log_without_the_key_fails_the_filter_and_stops_the_split(tmp_path: Path) -> None:
    root = sample_store(tmp_path)
    set_log_meta(root, {n: {"user": u} for n, u in USERS.items() if n != "ICE/11"})
    store = Store.open(root)
    kept = create_dataset(
        store, "known", DatasetSpec(kind="window", filters=("meta.user in {alice, bob}",), folds=3)
    ).version
    data = load_dataset(store, kept.ref)
    assert "ICE/11" not in set(data.segments.column("log_name").to_pylist())
    assert "SANDY_LOAM/00" in set(data.segments.column("log_name").to_pylist())
    before = store.root.joinpath("tables", "datasets")
    versions_before = sorted(p.name for p in (before / "_delta_log").iterdir())
    with pytest.raises(DatasetError) as caught:
        create_dataset(store, "split", DatasetSpec(kind="window", split_by="meta.user", folds=3))
    message = str(caught.value)
    assert "--split meta.user: 1 of 6 chosen logs have no metadata field 'user': ICE/11" in message
    assert "--filter 'meta.user !='" in message
    assert sorted(p.name for p in (before / "_delta_log").iterdir()) == versions_before
    # the hint works: leaving the log out, the split runs
    spec = DatasetSpec(kind="window", filters=("meta.user !=",), split_by="meta.user", folds=3)
    assert create_dataset(store, "split", spec).version.counts["groups"] == 3


def test_a_store_from_before_meta_has_no_metadata_fields(tmp_path: Path) -> None:
    store = Store.open(sample_store(tmp_path))
    old = store.logs.read().drop_columns(["meta"])  # a logs table written before the column
    write_deltalake(str(store.logs.path), old, mode="overwrite", schema_mode="overwrite")
    assert "meta" not in DeltaTable(str(store.logs.path)).schema().to_arrow().names
    spec = DatasetSpec(kind="window", filters=("meta.user == alice",))
    with pytest.raises(DatasetError, match="no segments left"):
        create_dataset(store, "none", spec)
    with pytest.raises(DatasetError, match="6 of 6 chosen logs have no metadata field 'user'"):
        create_dataset(store, "none", DatasetSpec(kind="window", split_by="meta.user"))


def test_too_few_users_for_the_folds_are_named(users_root: Path) -> None:
    spec = DatasetSpec(kind="window", split_by="meta.user", folds=4)
    with pytest.raises(DatasetError) as caught:
        create_dataset(Store.open(users_root), "four", spec)
    assert str(caught.value) == (
        "3 groups cannot fill 4 folds without splitting a group: --split meta.user gives "
        "3 users (alice, bob, carol); use --folds 3 or fewer, or leave out --folds for one "
        "fold per group"
    )
    fitted = create_dataset(Store.open(users_root), "four", spec, fit_folds=True)
    assert fitted.version.spec.folds == 3
    assert fitted.notes == (
        "3 folds, one per user: --split meta.user gives 3 users, fewer than the default 4 "
        "folds (--folds N chooses)",
    )


def test_bad_meta_fields_are_named(users_root: Path) -> None:
    store = Store.open(users_root)
    with pytest.raises(DatasetError, match=r"unknown field 'meta'; fields: .* meta\.NAME"):
        create_dataset(store, "bad", DatasetSpec(kind="window", filters=("meta == x",)))
    with pytest.raises(DatasetError, match=r"--split 'meta\.': expected run, segment, meta\.NAME"):
        create_dataset(store, "bad", DatasetSpec(kind="window", split_by="meta."))


def test_leave_one_user_out_on_the_command_line(
    users_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = ["--store", users_root]
    argv = ["create", "lou", "--segments", "window", "--split", "meta.user", "--folds", "3"]
    assert dataset_cli(*argv, *store) == 0
    out, err = capsys.readouterr()
    assert "3 groups in 3 folds" in out and "rate 100 Hz" in out
    version = Catalog(Store.open(users_root)).resolve("lou")
    assert err.splitlines() == [f"warning: lou@1: {w}" for w in version.warnings]
    assert any(w.startswith("class ice has 1 user (bob)") for w in version.warnings)
    assert dataset_cli("show", "lou", *store) == 0
    shown = capsys.readouterr().out
    users = shown[shown.index("users by fold (segments)") :].split("\n\n")[0].splitlines()
    assert [line.split()[1] for line in users[2:]] == [
        version.group_name(g.group) for g in sorted(version.group_folds or (), key=lambda g: g.fold)
    ]
    assert "  class ice has 1 user (bob)" in shown
