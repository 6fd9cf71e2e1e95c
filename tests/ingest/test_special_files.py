"""Inputs that could block forever (issue 11 point 8): FIFOs, devices, /proc, refused by name
before a byte is read; inside a folder they are no part of any log."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ingest_cli

from terrainlog.errors import SourceError
from terrainlog.ingest import discover
from terrainlog.profiles import load_profile
from terrainlog.store import Store


@pytest.mark.parametrize(
    ("name", "profile"),
    [("x.bag", "ros2-generic"), ("x.mcap", "ros2-generic"), ("imu_00.csv", "husky-borealtc")],
)
def test_a_fifo_given_as_a_log_is_refused(tmp_path: Path, name: str, profile: str) -> None:
    fifo = tmp_path / name
    os.mkfifo(fifo)
    with pytest.raises(SourceError) as info:
        discover([fifo], load_profile(profile))
    assert str(fifo) in str(info.value) and "a FIFO, not a regular file" in str(info.value)


def test_a_link_to_a_device_is_refused(tmp_path: Path) -> None:
    link = tmp_path / "x.mcap"
    link.symlink_to("/dev/zero")
    with pytest.raises(SourceError, match=r"lies in /dev \(resolves to /dev/zero\)"):
        discover([link], load_profile("ros2-generic"))


def test_proc_is_refused() -> None:
    with pytest.raises(SourceError, match="lies in /proc"):
        discover([Path("/proc/self")], load_profile("ros2-generic"))


def _run_with(tmp_path: Path, sample_dir: Path, make: str) -> Path:
    """SNOW/pro_00.csv, real, beside SNOW/imu_00.csv made by `make` (a special file)."""
    folder = tmp_path / "RUN" / "SNOW"
    folder.mkdir(parents=True)
    (folder / "pro_00.csv").write_bytes((sample_dir / "SNOW" / "pro_00.csv").read_bytes())
    imu = folder / "imu_00.csv"
    if make == "fifo":
        os.mkfifo(imu)
    elif make == "dangling":
        imu.symlink_to(tmp_path / "gone.csv")
    else:
        imu.symlink_to(make)
    return imu


SPECIAL = [
    ("fifo", "a FIFO, not a regular file"),
    ("/dev/zero", r"lies in /dev (resolves to /dev/zero)"),
    ("/proc/kmsg", r"lies in /proc (resolves to /proc/kmsg)"),  # reading it blocks forever
    ("/proc/self/status", "lies in /proc (resolves to /proc/"),  # it would be read as data
    ("dangling", "a link to a file that does not exist"),
]


@pytest.mark.parametrize(("make", "problem"), SPECIAL, ids=[m for m, _ in SPECIAL])
def test_a_special_file_inside_a_run_folder_fails_its_log_by_name(
    tmp_path: Path, sample_dir: Path, make: str, problem: str
) -> None:
    """Issue 24: a FIFO or a /dev/zero link named imu_00.csv was taken as absent (the run
    ingested without an IMU), a link to /proc/kmsg hung ingest, one to /proc/self/status was
    read as data. Each now fails its log, naming the file, in a bounded time."""
    imu = _run_with(tmp_path, sample_dir, make)
    store = tmp_path / "store"
    argv = [str(tmp_path / "RUN"), "--profile", "husky-borealtc", "--store", str(store)]
    done = subprocess.run(
        [sys.executable, "-m", "terrainlog", "ingest", *argv, "--no-progress", "--json"],
        capture_output=True,
        text=True,
        timeout=120,  # the failure signal for a hang
        check=False,
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    (outcome,) = json.loads(done.stdout)
    assert outcome["status"] == "failed"
    assert outcome["error"].startswith(f"{imu}: ") and problem in outcome["error"]
    assert Store.open(store).logs_table().num_rows == 0


def test_a_special_mcap_inside_a_folder_fails_by_name(tmp_path: Path) -> None:
    """A FIFO named x.mcap among bags was skipped without a word; now its log fails."""
    os.mkfifo(tmp_path / "x.mcap")
    (log,) = discover([tmp_path], load_profile("ros2-generic"))
    assert log.path == tmp_path / "x.mcap"
    argv = [str(tmp_path), "--profile", "ros2-generic", "--store", str(tmp_path / "store")]
    assert ingest_cli(*argv) == 1
