"""CSV logs through husky-borealtc: values, labels, units and every bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli, read_store_logs, snapshot, write_profile

from terrainlog.normalized import NormalizedLog
from terrainlog.store import Store

NS = 1e9


def normalised(store: Path, name: str) -> Path:
    row = next(r for r in read_store_logs(store) if r["name"] == name)
    return Store.open(store).objects.path_of(row["object_sha256"])


def copy_run(src: Path, dst: Path, terrain: str, run: str) -> Path:
    folder = dst / terrain
    folder.mkdir(parents=True, exist_ok=True)
    for kind in ("imu", "pro"):
        f = src / terrain / f"{kind}_{run}.csv"
        if f.exists():
            shutil.copy(f, folder / f.name)
    return folder


@pytest.fixture
def sample_store(tmp_path: Path, sample_dir: Path) -> Path:
    store = tmp_path / "store"
    assert ingest_cli(str(sample_dir), "--profile", "husky-borealtc", "--store", str(store)) == 0
    return store


def test_sample_runs_register_with_terrain_from_folder(sample_store: Path) -> None:
    rows = {r["name"]: r for r in read_store_logs(sample_store)}
    assert set(rows) == {
        "ASPHALT/02",
        "FLOORING/01",
        "ICE/11",
        "MIXED/00",
        "SANDY_LOAM/00",
        "SNOW/00",
    }
    assert rows["ICE/11"]["terrain"] == "ice"
    assert rows["ICE/11"]["channels"] == ["imu", "wheels", "travel"]
    assert rows["ICE/11"]["rate_hz"] == 100.0
    assert rows["MIXED/00"]["terrain"] is None  # labelled per row instead
    assert rows["MIXED/00"]["channels"] == ["wheels", "source_label", "travel"]
    assert any("no imu file" in w for w in rows["MIXED/00"]["warnings"])


def test_imu_equals_source_and_wheels_are_its_linear_interpolation(
    sample_store: Path, sample_dir: Path
) -> None:
    imu = pd.read_csv(sample_dir / "ICE" / "imu_11.csv")
    pro = pd.read_csv(sample_dir / "ICE" / "pro_11.csv")
    with NormalizedLog(normalised(sample_store, "ICE/11")) as log:
        t = (log.times_ns() - log.clock_start_ns) / NS
        a = log.read("imu", ["linear_acceleration.z", "angular_velocity.x"])
        w = log.read("wheels", ["left.linear_speed", "right.current"])
    k = np.round(imu.time.to_numpy() * 100).astype(int)  # IMU stamps lie on the 100 Hz clock
    np.testing.assert_allclose(a.values[0, k], imu.az, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.values[1, k], imu.wx, rtol=0, atol=1e-12)
    inside = w.valid
    assert inside.sum() == np.sum((t >= 0) & (t <= pro.time.iloc[-1] + 1e-9))
    np.testing.assert_allclose(
        w.values[0, inside], np.interp(t[inside], pro.time, pro.velL), atol=1e-9
    )
    np.testing.assert_allclose(
        w.values[1, inside], np.interp(t[inside], pro.time, pro.curR), atol=1e-9
    )
    after_imu = t > imu.time.iloc[-1] + 1e-9  # the IMU file stops before the wheel file
    assert not a.valid[after_imu].any() and a.valid[~after_imu].all()


def test_mixed_run_keeps_per_row_labels(sample_store: Path, sample_dir: Path) -> None:
    pro = pd.read_csv(sample_dir / "MIXED" / "pro_00.csv", keep_default_na=False)
    with NormalizedLog(normalised(sample_store, "MIXED/00")) as log:
        labels = log.read("source_label")
        names = __import__("json").loads(log.metadata["terrainlog"]["label_names"])
        t = (log.times_ns() - log.clock_start_ns) / NS
    assert names["source_label"] == ["asphalt", "flooring", "snow"]
    row = np.searchsorted(pro.time.to_numpy(), t + 1e-9, side="right") - 1
    expected = pro.terrain.to_numpy()[row]
    got = labels.values[0]
    for code, name in enumerate(names["source_label"]):
        assert np.array_equal(got == code, expected == name.upper())
    assert np.array_equal(got == -1, expected == "")
    assert (got == -1).any() and (got >= 0).any()


def test_same_bytes_twice_change_nothing(
    sample_store: Path, sample_dir: Path, tmp_path: Path
) -> None:
    before = snapshot(sample_store)
    assert (
        ingest_cli(str(sample_dir), "--profile", "husky-borealtc", "--store", str(sample_store))
        == 0
    )
    moved = copy_run(sample_dir, tmp_path / "elsewhere", "ICE", "11")  # same bytes, new place
    assert ingest_cli(str(moved), "--profile", "husky-borealtc", "--store", str(sample_store)) == 0
    assert snapshot(sample_store) == before


@pytest.mark.parametrize(("unit", "scale"), [("ms", 1e3), ("us", 1e6), ("ns", 1e9)])
def test_time_column_units(tmp_path: Path, sample_dir: Path, unit: str, scale: float) -> None:
    folder = copy_run(sample_dir, tmp_path / "src", "ASPHALT", "02")
    for f in folder.glob("*.csv"):
        frame = pd.read_csv(f)
        frame["time"] = frame["time"] * scale
        frame.to_csv(f, index=False)

    def to_unit(raw: dict) -> None:  # type: ignore[type-arg]
        raw["name"] = f"husky-{unit}"
        for spec in raw["csv"]["files"].values():
            spec["time"]["unit"] = unit

    profile = write_profile(tmp_path, "husky-borealtc", to_unit)
    ref_store, store = tmp_path / "ref", tmp_path / "store"
    assert (
        ingest_cli(
            str(sample_dir / "ASPHALT"), "--profile", "husky-borealtc", "--store", str(ref_store)
        )
        == 0
    )
    assert ingest_cli(str(folder), "--profile", str(profile), "--store", str(store)) == 0
    with (
        NormalizedLog(normalised(ref_store, "ASPHALT/02")) as a,
        NormalizedLog(normalised(store, "ASPHALT/02")) as b,
    ):
        assert a.sample_count == b.sample_count
        np.testing.assert_allclose(a.read("wheels").values, b.read("wheels").values, atol=1e-9)


def test_iso8601_time_column(tmp_path: Path, sample_dir: Path) -> None:
    folder = copy_run(sample_dir, tmp_path / "src", "ASPHALT", "02")
    start = pd.Timestamp("2024-01-31T10:00:00Z")
    for f in folder.glob("*.csv"):
        frame = pd.read_csv(f)
        frame["time"] = (start + pd.to_timedelta(frame["time"], unit="s")).map(
            lambda x: x.isoformat()
        )
        frame.to_csv(f, index=False)

    def to_iso(raw: dict) -> None:  # type: ignore[type-arg]
        raw["name"] = "husky-iso"
        for spec in raw["csv"]["files"].values():
            spec["time"]["unit"] = "iso8601"

    store = tmp_path / "store"
    assert (
        ingest_cli(
            str(folder),
            "--profile",
            str(write_profile(tmp_path, "husky-borealtc", to_iso)),
            "--store",
            str(store),
        )
        == 0
    )
    row = read_store_logs(store)[0]
    assert row["start_ns"] == start.value
    assert row["duration_s"] == pytest.approx(9.84, abs=0.01)


# --- bad input: a clear message naming the file, exit 1, and the store untouched ------------


def _damage(folder: Path, kind: str, change) -> Path:  # type: ignore[no-untyped-def]
    f = next(folder.glob(f"{kind}_*.csv"))
    change(f)
    return f


def _edit_frame(edit):  # type: ignore[no-untyped-def]
    def change(f: Path) -> None:
        frame = pd.read_csv(f, dtype=str, keep_default_na=False)
        edit(frame)
        frame.to_csv(f, index=False)

    return change


def _set(column: str, row: int, value: str):  # type: ignore[no-untyped-def]
    def edit(frame: pd.DataFrame) -> None:
        frame.loc[row, column] = value

    return _edit_frame(edit)


def _shift_time_from(row: int, seconds: float):  # type: ignore[no-untyped-def]
    def edit(frame: pd.DataFrame) -> None:
        t = frame["time"].astype(float)
        t.iloc[row:] += seconds
        frame["time"] = t.astype(str)

    return edit


def _in_g(frame: pd.DataFrame) -> None:
    for axis in ("ax", "ay", "az"):
        frame[axis] = (frame[axis].astype(float) / 9.80665).astype(str)


BAD = [
    ("pro", lambda f: f.write_bytes(b""), "empty file"),
    ("pro", lambda f: f.write_text("time,curL,curR,velL,velR\n"), "has a header but no rows"),
    (
        "pro",
        _edit_frame(lambda fr: fr.pop("velL")),
        "channel wheels needs column 'velL', which is missing",
    ),
    (
        "pro",
        _edit_frame(lambda fr: fr.pop("time")),
        "no time column 'time'",
    ),
    ("imu", _set("ax", 5, "0.1.2"), "column 'ax' is not numeric: line 7 holds '0.1.2'"),
    ("pro", _set("time", 3, ""), "time column 'time': line 5 has no time"),
    ("imu", _edit_frame(_in_g), "an IMU that measures gravity reads about 9.81; check the unit"),
    ("imu", _edit_frame(_shift_time_from(40, 700.0)), "clock jumps forward by 700.0"),
    ("imu", _edit_frame(_shift_time_from(40, -5.0)), "clock jumps back by 4.99"),
    ("pro", lambda f: f.write_bytes(b"\xff\xfe\x00garbage\x00" * 20), "not a readable CSV file"),
]


@pytest.mark.parametrize(("kind", "change", "problem"), BAD)
def test_bad_csv_is_named_and_leaves_the_store_unchanged(
    tmp_path: Path,
    sample_store: Path,
    sample_dir: Path,
    kind: str,
    change,  # type: ignore[no-untyped-def]
    problem: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder = copy_run(sample_dir, tmp_path / "bad", "SNOW", "00")
    damaged = _damage(folder, kind, change)
    before = snapshot(sample_store)
    capsys.readouterr()
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(sample_store)) == 1
    err = capsys.readouterr().err
    assert "FAILED SNOW/00" in err
    assert problem in err
    assert str(damaged) in err or str(folder.resolve()) in err
    assert snapshot(sample_store) == before


@pytest.mark.parametrize(
    ("policy", "edit", "problem"),
    [
        ("nan", _set("ax", 10, "nan"), "1 sample with NaN or inf"),
        ("duplicates", _set("time", 10, "0.09"), "1 duplicate timestamps"),
        ("non_monotonic", _set("time", 10, "0.085"), "earlier than the sample before them"),
    ],
)
def test_rejecting_policies(
    tmp_path: Path,
    sample_dir: Path,
    policy: str,
    edit,  # type: ignore[no-untyped-def]
    problem: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    folder = copy_run(sample_dir, tmp_path / "src", "SNOW", "00")
    repaired_store, strict_store = tmp_path / "repair", tmp_path / "strict"
    _damage(folder, "imu", edit)

    def strict(raw: dict) -> None:  # type: ignore[type-arg]
        raw["name"] = "husky-strict"
        raw["timestamps"] = {policy: "reject"}

    assert (
        ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(repaired_store)) == 0
    )
    assert problem in capsys.readouterr().err  # repaired, with a warning
    profile = write_profile(tmp_path, "husky-borealtc", strict)
    assert ingest_cli(str(folder), "--profile", str(profile), "--store", str(strict_store)) == 1
    assert problem in capsys.readouterr().err
    # The store this call created stays, valid and empty: removing it could delete a store
    # that another ingest started at the same moment is writing into.
    assert Store.open(strict_store).log_ids() == set()


def test_good_logs_land_when_others_fail(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "src"
    copy_run(sample_dir, src, "ICE", "11")
    bad = copy_run(sample_dir, src, "SNOW", "00")
    (bad / "pro_00.csv").write_bytes(b"")
    store = tmp_path / "store"
    assert ingest_cli(str(src), "--profile", "husky-borealtc", "--store", str(store)) == 1
    captured = capsys.readouterr()
    assert "1 ingested, 0 unchanged, 1 failed" in captured.out
    assert f"FAILED SNOW/00: {bad.resolve() / 'pro_00.csv'}: empty file" in captured.err
    assert [r["name"] for r in read_store_logs(store)] == ["ICE/11"]


def test_truncated_last_line_is_dropped_with_a_warning(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = copy_run(sample_dir, tmp_path / "src", "ICE", "11")
    imu = folder / "imu_11.csv"
    data = imu.read_bytes()
    imu.write_bytes(data[: len(data) - 30])  # cut inside the last line
    store = tmp_path / "store"
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(store)) == 0
    assert "imu_11.csv: its last line (line " in capsys.readouterr().err
    assert any("has no line end" in w for w in read_store_logs(store)[0]["warnings"])


def test_a_number_cut_short_on_the_last_line_is_not_kept(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 24: a file cut inside the last number (3.14159 kept as 3.1) has every field, so
    it parsed as a shorter number without a word. A last line without a line end is torn:
    dropped with a warning naming the file and line."""
    folder = copy_run(sample_dir, tmp_path / "src", "ICE", "11")
    imu = folder / "imu_11.csv"
    data = imu.read_bytes()
    rows = data.count(b"\n") - 1
    imu.write_bytes(data[:-3])  # the line end and two digits of the last number
    store = tmp_path / "store"
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(store)) == 0
    err = capsys.readouterr().err
    assert f"imu_11.csv: its last line (line {rows + 1}," in err and "dropped" in err
    (row,) = read_store_logs(store)
    (imu_stats,) = [c for c in row["channel_stats"] if c["channel"] == "imu"]
    assert imu_stats["source_samples"] == rows - 1


def test_run_without_its_required_file(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = copy_run(sample_dir, tmp_path / "src", "ICE", "11")
    (folder / "pro_11.csv").unlink()
    assert (
        ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(tmp_path / "store"))
        == 1
    )
    err = capsys.readouterr().err
    assert "run ICE/11 has no pro file (a name matching pro_(?P<run>\\d+)\\.csv)" in err
