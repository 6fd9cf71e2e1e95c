"""Inputs ingest accepted without a word (issue 24, point 6): values of 1e300 now warn,
naming the channel and field; files of one run that share no time are an error."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from conftest import ingest_cli, read_store_logs

from terrainlog.store import Store


def _run(sample_dir: Path, dst: Path) -> Path:
    folder = dst / "ICE"
    folder.mkdir(parents=True)
    for name in ("imu_11.csv", "pro_11.csv"):
        shutil.copy(sample_dir / "ICE" / name, folder / name)
    return folder


def _edit_rows(path: Path, edit) -> None:  # type: ignore[no-untyped-def]
    header, *rows = path.read_text().splitlines()
    path.write_text("\n".join([header, *(edit(i, r) for i, r in enumerate(rows))]) + "\n")


def test_a_value_of_1e300_is_named_in_a_warning(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _run(sample_dir, tmp_path / "src")

    def huge(i: int, row: str) -> str:
        cells = row.split(",")
        if i == 100:
            cells[2] = "1e300"  # wy: angular_velocity.y
        return ",".join(cells)

    _edit_rows(folder / "imu_11.csv", huge)
    store = tmp_path / "store"
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(store)) == 0
    err = capsys.readouterr().err
    assert "channel imu: field angular_velocity.y reaches 1e+300 rad/s" in err
    assert "implausible magnitude" in err
    (row,) = read_store_logs(store)
    assert any("angular_velocity.y reaches 1e+300" in w for w in row["warnings"])


def test_ordinary_values_give_no_magnitude_warning(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _run(sample_dir, tmp_path / "src")
    store = tmp_path / "store"
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(store)) == 0
    assert "implausible magnitude" not in capsys.readouterr().err


def test_files_of_one_run_without_common_time_are_an_error(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The red-team's IMU and wheel files 1,000 s apart were stored as one 1,009 s log."""
    folder = _run(sample_dir, tmp_path / "src")

    def later(_: int, row: str) -> str:
        time, rest = row.split(",", 1)
        return f"{float(time) + 1000.0!r},{rest}"

    _edit_rows(folder / "pro_11.csv", later)
    store = tmp_path / "store"
    assert ingest_cli(str(folder), "--profile", "husky-borealtc", "--store", str(store)) == 1
    err = capsys.readouterr().err
    assert "its sources share no time (imu_11.csv 0-" in err
    assert "pro_11.csv 1000-" in err and "not one recording" in err
    assert Store.open(store).logs_table().num_rows == 0
