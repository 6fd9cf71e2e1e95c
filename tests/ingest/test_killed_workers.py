"""A SIGKILLed ingest leaves no worker processes behind (issue 11 point 11)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

TOKEN_VAR = "TERRAINLOG_TEST_RUN"


def _processes_with(token: str) -> list[int]:
    """Pids of the processes whose environment carries the token (the ingest's descendants)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes()
        except OSError:  # gone, or not ours
            continue
        if f"{TOKEN_VAR}={token}".encode() in environ.split(b"\0"):
            found.append(int(entry.name))
    return found


def _wait_for(check, seconds: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(0.1)
    return bool(check())


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux /proc")
def test_killed_ingest_leaves_no_workers(tmp_path: Path, sample_dir: Path) -> None:
    data = tmp_path / "data"
    for i in range(40):  # enough work for the kill to land mid-run
        shutil.copytree(sample_dir / "SNOW", data / f"SNOW{i:02d}")
    token = uuid.uuid4().hex
    argv = [sys.executable, "-m", "terrainlog", "ingest", str(data), "--profile"]
    argv += ["husky-borealtc", "--store", str(tmp_path / "store"), "--jobs", "2", "--no-progress"]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, TOKEN_VAR: token},
    )
    try:
        # the ingest and its two workers (forked from it)
        assert _wait_for(lambda: len(_processes_with(token)) >= 3, 60), "workers never started"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        for pipe in (proc.stdout, proc.stderr):  # not communicate(): orphans would hold them
            assert pipe is not None
            pipe.close()
    assert _wait_for(lambda: not _processes_with(token), 10), _processes_with(token)
