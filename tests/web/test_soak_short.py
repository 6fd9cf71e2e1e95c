"""The soak's short variant (`bench/soak.py --seconds 40`): three labellers in chromium on two
servers over one folder store while `retrain --every` runs and a new log arrives (ingest,
then predict). Every press the page answered by moving on is one event in the store, none
twice, no segment labelled by two people, no thread stuck past the watchdog, `store verify`
finds no fault, and both servers exit on SIGTERM. The full soak (30 min, or on s3://) is
the slow test below and `python bench/soak.py`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from ui_support import BROWSER_TEST

pytestmark = BROWSER_TEST
SOAK = Path(__file__).resolve().parents[2] / "bench" / "soak.py"


def soak(out: Path, *args: str, timeout_s: float) -> dict[str, Any]:
    figures = out / "soak.json"
    done = subprocess.run(
        [sys.executable, str(SOAK), *args, "--json", str(figures)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    print(done.stdout)
    result: dict[str, Any] = json.loads(figures.read_text())
    return result


def check(result: dict[str, Any], least_presses: int) -> None:
    per = result["events"]["per_labeller"]
    assert set(per) == {"ana", "bob", "cat"}
    for name, counts in per.items():
        assert counts["pressed"] >= least_presses, (name, counts)
        assert counts["lost"] == 0 and counts["duplicated"] == 0, (name, counts)
        assert counts["unexpected"] == 0 and counts["unanswered"] == 0, (name, counts)
        assert counts["found"] == counts["pressed"], (name, counts)
    assert result["events"]["segments_by_two"] == []
    assert result["events"]["model_events"] > 0  # retrain's and predict's suggestions
    assert result["stuck_threads"] == []
    assert result["server_failures"] == []  # no traceback in the servers' output
    assert result["verify_faults"] == []
    assert all(s < 10 for s in result["exit_after_sigterm_s"])
    assert result["retrain_cycles"]["failed"] == 0
    assert result["retrain_cycles"]["did_work"] + result["retrain_cycles"]["nothing_to_do"] >= 1
    assert result["arrivals"] and all("exit 0" in line for line in result["arrivals"])


def test_a_short_soak_loses_nothing_and_never_sticks(tmp_path: Path) -> None:
    result = soak(
        tmp_path,
        *("--seconds", "40", "--slice-s", "10", "--logs", "2", "--log-s", "20"),
        *("--arrive-s", "15", "--retrain-every", "15s"),
        timeout_s=600,
    )
    check(result, least_presses=3)


@pytest.mark.slow
def test_the_full_soak_on_a_folder_store(tmp_path: Path) -> None:
    check(soak(tmp_path, "--minutes", "30", timeout_s=3000), least_presses=100)


@pytest.mark.slow
def test_the_full_soak_on_an_s3_store(tmp_path: Path) -> None:
    pytest.importorskip("moto.server")
    check(soak(tmp_path, "--minutes", "30", "--s3", timeout_s=3000), least_presses=100)
