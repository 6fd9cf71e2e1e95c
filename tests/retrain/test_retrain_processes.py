"""Real processes against a real store: two retrains at once, SIGKILL at several points
followed by a clean retrain, and the `--every` loop stopped by SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from retrain_helpers import BAD, GOOD, REPO, retrain_store, write_config

from terrainlog.datasets.catalog import Catalog
from terrainlog.retrain import RetrainTables, load_config, retrain
from terrainlog.retrain.lock import holder_of
from terrainlog.store import Store
from terrainlog.store.verify import verify

KILLER = Path(__file__).with_name("retrain_killer.py")
TERRAINLOG = [sys.executable, "-m", "terrainlog"]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def _killer(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(KILLER), *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*TERRAINLOG, "retrain", *args],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _wait_for_line(proc: subprocess.Popen[str], text: str, timeout: float = 120.0) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if text in line:
            return
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no {text!r} from the process (rc {proc.poll()})")


def test_two_retrains_at_once(tmp_path: Path) -> None:
    root = retrain_store(tmp_path)
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    flag = tmp_path / "go"
    first = _killer(str(root), str(config), "pause", "run", str(flag))
    _wait_for_line(first, "paused")
    assert holder_of(root)["pid"] == first.pid
    busy = _cli("--config", str(config), "--store", str(root))
    assert busy.returncode == 1
    assert f"pid {first.pid}" in busy.stderr and "holds" in busy.stderr
    assert "one retrain runs at a time" in busy.stderr
    waiter = subprocess.Popen(
        [*TERRAINLOG, "retrain", "--config", str(config), "--store", str(root), "--wait", "120"],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)
    assert waiter.poll() is None  # waiting for the lock
    flag.touch()
    assert first.wait(120) == 0
    out, _err = waiter.communicate(timeout=120)
    assert waiter.returncode == 0 and out.startswith("nothing to do: no table moved")
    assert len(RetrainTables(Store.open(root)).records_of("terrain")) == 1


def _clean_state(root: Path, config: Path) -> None:
    """After a clean retrain: one record, one promotion, one dataset version, one run per
    candidate, the current run's suggestions once, and a whole store."""
    store = Store.open(root)
    assert verify(store, deep=False) == []
    tables = RetrainTables(store)
    [record] = tables.records_of("terrain")
    events = tables.events_of("terrain")
    assert [e.action for e in events] == ["promote"] and events[0].run_id == record["current_run"]
    assert [v.ref for v in Catalog(store).versions_of("terrain")] == ["terrain@1"]
    runs = {r["run_id"] for r in store.runs.read(columns=["run_id"]).to_pylist()}
    assert runs == {c["run_id"] for c in json.loads(record["candidates"])}
    labels = store.labels.read(columns=["segment_id", "origin"]).to_pylist()
    mine = [e["segment_id"] for e in labels if e["origin"] == f"model:{record['current_run']}"]
    assert mine and len(mine) == len(set(mine))
    again = retrain(store, load_config(config))
    assert not again.did_work


KILL_POINTS = [
    pytest.param("dataset", marks=pytest.mark.slow),
    pytest.param("run", marks=pytest.mark.slow),
    "record",
    pytest.param("recorded", marks=pytest.mark.slow),
    pytest.param("cursor", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("point", KILL_POINTS)
def test_sigkill_then_a_clean_retrain(tmp_path: Path, point: str) -> None:
    root = retrain_store(tmp_path)
    config = write_config(tmp_path / "retrain.yaml", [GOOD, BAD])
    killed = _killer(str(root), str(config), "kill", point)
    assert killed.wait(180) == -signal.SIGKILL, killed.stderr.read() if killed.stderr else ""
    store = Store.open(root)  # recovers what the killed one left
    tables = RetrainTables(store)
    landed = point in ("recorded", "cursor")
    assert len(tables.records_of("terrain")) == (1 if landed else 0)
    assert (tables.current("terrain") is not None) == landed
    outcome = retrain(store, load_config(config))
    assert outcome.did_work and outcome.decision == "first"
    assert outcome.message.startswith("finished cut-off") == landed
    # finished runs of the killed retrain are reused (a cut-off one reports its own record)
    reused = {"dataset": [False, False], "run": [True, False], "record": [True, True]}
    assert [c["reused"] for c in outcome.candidates] == reused.get(point, [False, False])
    _clean_state(root, config)


def test_every_runs_cycles_and_stops_on_sigterm(tmp_path: Path) -> None:
    root = retrain_store(tmp_path)
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    argv = ["--config", str(config), "--store", str(root), "--every", "0.5s", "--json"]
    loop = subprocess.Popen(
        [*TERRAINLOG, "retrain", *argv],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    outcomes: list[dict] = []  # type: ignore[type-arg]
    assert loop.stdout is not None and loop.stderr is not None
    errors: list[str] = []
    drain = threading.Thread(target=lambda: errors.extend(loop.stderr), daemon=True)  # type: ignore[union-attr, arg-type]
    drain.start()
    while len(outcomes) < 3:
        line = loop.stdout.readline()
        assert line, f"the loop ended early: {''.join(errors)}"
        outcomes.append(json.loads(line))
    loop.send_signal(signal.SIGTERM)  # its wait between cycles is an Event's: ends at once
    assert loop.wait(120) == 0  # no bound on how fast: a loaded machine decides that
    drain.join(30)
    assert [o["did_work"] for o in outcomes] == [True, False, False]
    assert outcomes[0]["decision"] == "first"
    log = "".join(errors)
    assert "cycle 3" in log and "stopped after" in log


@pytest.mark.slow
def test_sigterm_during_a_retrain_rolls_it_back(tmp_path: Path) -> None:
    root = retrain_store(tmp_path)
    config = write_config(tmp_path / "retrain.yaml", [GOOD, BAD])
    argv = ["--config", str(config), "--store", str(root), "--every", "1h"]
    loop = subprocess.Popen(
        [*TERRAINLOG, "retrain", *argv],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert loop.stderr is not None
    for line in loop.stderr:
        if "training" in line:
            break
    loop.send_signal(signal.SIGTERM)
    assert loop.wait(120) == 0  # not after the retrain: it says so and nothing landed
    assert "stopped during a retrain" in loop.stderr.read()
    store = Store.open(root)
    assert verify(store, deep=False) == []
    assert RetrainTables(store).records_of("terrain") == []
    assert retrain(store, load_config(config)).decision == "first"
