"""Progress bars: drawn (carriage-return frames on stderr) only when stderr is a terminal,
never into a pipe or a log file, and never with --no-progress; every long command takes it.
Real processes: stderr a pipe, or the slave side of a real pseudo-terminal (pty)."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest
from conftest import SAMPLE
from store_helpers import REPO, ingest_into

from terrainlog.cli import main

LONG_COMMANDS = [
    ["ingest"],
    ["train"],
    ["retrain"],
    ["dataset", "create"],
    ["store", "verify"],
    ["predict"],
    ["segment"],
    ["ablation"],
]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "100"}


def _on_a_terminal(*args: str) -> tuple[int, str]:
    """`python -m terrainlog ARGS` with stderr on a pseudo-terminal: its exit code and what
    the terminal received."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 24x100
    with subprocess.Popen(
        [sys.executable, "-m", "terrainlog", *args],
        stdout=subprocess.DEVNULL,
        stderr=slave,
        env=_env(),
        cwd=REPO,
    ) as proc:
        os.close(slave)
        received = b""
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: the child closed its side
                break
            if not chunk:
                break
            received += chunk
        code = proc.wait(timeout=120)
    os.close(master)
    return code, received.decode(errors="replace")


def _into_a_pipe(*args: str) -> tuple[int, str]:
    done = subprocess.run(
        [sys.executable, "-m", "terrainlog", *args],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=REPO,
        timeout=120,
        check=False,
    )
    return done.returncode, done.stderr


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("progress") / "store"
    ingest_into(root, SAMPLE / "ICE", SAMPLE / "SNOW")
    return root


@pytest.mark.parametrize("words", LONG_COMMANDS, ids=" ".join)
def test_every_long_command_takes_no_progress(
    words: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main([*words, "--help"])
    assert "--no-progress" in capsys.readouterr().out


def test_ingest_into_a_pipe_writes_no_frames_and_on_a_terminal_draws_a_bar(
    tmp_path: Path,
) -> None:
    code, err = _into_a_pipe(
        "ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc", "--store",
        str(tmp_path / "a"),
    )  # fmt: skip
    assert code == 0 and "\r" not in err
    code, seen = _on_a_terminal(
        "ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc", "--store",
        str(tmp_path / "b"),
    )  # fmt: skip
    assert code == 0
    assert "\r" in seen and "1/1" in seen and "log" in seen  # tqdm's frames: 0/1, then 1/1
    code, seen = _on_a_terminal(
        "ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc", "--store",
        str(tmp_path / "c"), "--no-progress",
    )  # fmt: skip
    assert code == 0 and "\r" not in seen.replace("\r\n", "\n")


def test_segment_verify_create_train_predict_draw_on_a_terminal_only(two_logs: Path) -> None:
    s = ["--store", str(two_logs)]
    create = ["dataset", "create", "w", "--segments", "window", "--split", "segment"]
    create += ["--filter", "param.length_s == 2.56"]
    steps = [
        (["segment", "--kind", "window", "--param", "length_s=2", *s], "2/2"),
        (["store", "verify", *s], "check"),
        ([*create, "--folds", "2", *s], "3/3"),
        (["train", "--dataset", "w@1", "--pipeline", "alof-adaboost", "--param",
          "n_estimators=5", *s], "3/3"),  # two folds and the final fit
    ]  # fmt: skip
    for argv, frame in steps:
        code, seen = _on_a_terminal(*argv)
        assert code == 0, seen
        assert "\r" in seen.replace("\r\n", "\n") and frame in seen, (argv, seen)
    from terrainlog.store import Store

    run = Store.open(two_logs).runs.read().to_pylist()[0]["run_id"]
    code, seen = _on_a_terminal("predict", "--run", run, "ICE/11", *s)
    assert code == 0 and "4/4" in seen, seen
    for argv, _frame in [*steps[:2], (["predict", "--run", run, *s], "")]:
        code, err = _into_a_pipe(*argv)
        assert code == 0 and "\r" not in err, (argv, err)
