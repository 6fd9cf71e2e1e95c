"""Runtime failures are one line and exit 1 (a Ray instance that cannot start, a cluster
that is not there), `models promote` refuses a mistyped model name, a failed retrain states
each cause once and `models show` names the dataset version it left, and LOG arguments take
log names as well as id prefixes."""

from __future__ import annotations

import json
import shutil
import socket
from pathlib import Path

import pytest
import yaml
from conftest import SAMPLE, ingest_cli
from store_helpers import run_cli

from terrainlog.cli import main


def _one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("terrainlog: error: ") and "Traceback" not in err
    return lines[0]


def test_a_ray_instance_that_cannot_start_is_one_line(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    done = run_cli(
        "ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc",
        "--store", str(tmp_path / "store"), "--engine", "ray", "--no-progress",
        env={"RAY_TMPDIR": str(blocker / "ray")},
    )  # fmt: skip
    assert done.returncode == 1
    line = _one_line_error(done.stderr)
    assert "could not start or join a local Ray instance" in line and "Not a directory" in line


def test_a_closed_loopback_port_is_one_line(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a port nothing listens on once the probe closes
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    done = run_cli(
        "ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc",
        "--store", str(tmp_path / "store"), "--engine", "ray", "--address",
        f"127.0.0.1:{port}", "--no-progress",
    )  # fmt: skip
    assert done.returncode == 1
    assert f"--address 127.0.0.1:{port}: no Ray cluster answers there" in _one_line_error(
        done.stderr
    )


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("failures") / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    return root


def _config(path: Path, split: str, estimators: list[int]) -> Path:
    config = {
        "name": "terrain",
        "dataset": {
            "segments": "window",
            "folds": 2,
            "channels": ["imu"],
            "filters": ["channels has imu", "param.length_s == 2.56"],
            "split": split,
        },
        "candidates": [
            {"pipeline": "alof-adaboost", "params": {"n_estimators": n}} for n in estimators
        ],
        "promotion": {"metric": "macro_f1", "margin": 0.01},
        "predict": False,
    }
    path.write_text(yaml.safe_dump(config))
    return path


def test_promote_create_and_a_failed_retrain(
    sample: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "store"
    shutil.copytree(sample, root)
    s = ["--store", str(root)]
    assert main(["retrain", "--config", str(_config(tmp_path / "a.yaml", "segment", [5])), *s]) == 0
    capsys.readouterr()
    from terrainlog.retrain.records import RetrainTables
    from terrainlog.store import Store

    run = RetrainTables(Store.open(root)).current("terrain")
    assert run is not None
    # a mistyped model name is refused, naming the models there are
    assert main(["models", "promote", "terain", run.run_id, *s]) == 1
    line = _one_line_error(capsys.readouterr().err)
    assert "no model named 'terain'; models: terrain" in line and "--create" in line
    assert main(["models", "list", "--json", *s]) == 0
    assert capsys.readouterr().out.count("\n") == 1  # still one model
    assert main(["models", "promote", "other", run.run_id, "--create", *s]) == 0
    assert "model other: run" in capsys.readouterr().out

    # run-wise folds of one run per terrain: both candidates fail for the same reason
    failing = _config(tmp_path / "b.yaml", "run", [5, 8])
    assert main(["retrain", "--config", str(failing), *s]) == 1
    err = capsys.readouterr().err.splitlines()
    line = err[-1]
    assert line.startswith("terrainlog: error: retrain of terrain failed: no candidate trained")
    assert "alof-adaboost(n_estimators=5), alof-adaboost(n_estimators=8): " in line
    assert line.count("which its training part lacks") == 1, line  # the cause, once
    assert "dataset terrain@2 was recorded; no retrain record names it" in line
    # the retrain's fix is its config key, not train's option
    assert "set allow_untestable: true in the retrain config" in line
    assert "--allow-untestable" not in line
    assert main(["models", "show", "terrain", *s]) == 0
    shown = capsys.readouterr().out
    assert "dataset versions no retrain record names" in shown and "terrain@2" in shown
    assert main(["models", "show", "terrain", "--json", *s]) == 0
    assert '{"type": "unrecorded_dataset", "dataset": "terrain@2"}' in capsys.readouterr().out

    # a model promoted by hand (`--create`), then its first retrain fails; and a name whose
    # very first retrain fails: `models show` names the version each recorded
    assert main(["models", "promote", "typo", run.run_id, "--create", *s]) == 0
    capsys.readouterr()
    for name in ("typo", "fresh"):
        config = yaml.safe_load(failing.read_text()) | {"name": name}
        (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(config))
        assert main(["retrain", "--config", str(tmp_path / f"{name}.yaml"), *s]) == 1
        line = capsys.readouterr().err.splitlines()[-1]
        assert f"dataset {name}@1 was recorded" in line and f"`models show {name}`" in line
        assert main(["models", "show", name, *s]) == 0
        shown = capsys.readouterr().out
        assert "failed retrain" in shown and f"on {name}@1: no candidate trained" in shown
        assert "retrain  finished" not in shown  # no empty table of retrains
        assert shown.rstrip().endswith(f"a `dataset create`): {name}@1"), shown
        assert main(["models", "show", name, "--json", *s]) == 0
        rows = [json.loads(r) for r in capsys.readouterr().out.splitlines()]
        (failure,) = [r for r in rows if r["type"] == "failure"]
        assert failure["dataset"] == f"{name}@1" and "T" in failure["time"]
        assert {"type": "unrecorded_dataset", "dataset": f"{name}@1"} in rows
    assert main(["models", "show", "fresh", *s]) == 0
    assert capsys.readouterr().out.startswith("model fresh: 0 events, 0 retrains, 1 failed")
    assert main(["models", "list", "--json", *s]) == 0
    listed = {m["name"]: m for m in map(json.loads, capsys.readouterr().out.splitlines())}
    assert listed["fresh"]["run_id"] is None and listed["fresh"]["retrains"] == 0
    assert main(["models", "list", *s]) == 0
    (fresh,) = [r for r in capsys.readouterr().out.splitlines() if r.startswith("fresh ")]
    assert fresh.split()[1:3] == ["-", "-"]  # no current run, no pipeline
    assert main(["store", "verify", "--no-progress", *s]) == 0  # the failures table is whole
    capsys.readouterr()


def test_log_names_work_wherever_a_log_is_named(
    sample: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.store import Store

    s = ["--store", str(sample)]
    logs = {r["name"]: r["log_id"] for r in Store.open(sample).logs_table().to_pylist()}
    by_name, by_prefix = [], []
    for ref, out in (("SNOW/00", by_name), (logs["SNOW/00"][:6], by_prefix)):
        assert main(["labels", "list", "--log", ref, *s]) == 0
        out.append(capsys.readouterr().out)
        assert main(["segment", "--kind", "window", "--log", ref, *s]) == 0
        out.append(capsys.readouterr().out)
        assert main(["segments", "--log", ref, *s]) == 0
        out.append(capsys.readouterr().out)
    assert by_name == by_prefix
    assert not by_name[0].startswith("0 labelled") and "SNOW/00" in by_name[1]
    assert main(["labels", "list", "--log", "NO/SUCH", *s]) == 1
    assert "0 logs have the id prefix or name 'NO/SUCH'" in capsys.readouterr().err


def test_profile_show_prints_a_builtin_and_checks_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from terrainlog.profiles import builtin_profiles

    assert main(["profile", "show", "sim-hexapod"]) == 0
    assert capsys.readouterr().out == builtin_profiles()["sim-hexapod"].read_text()
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: x\n")
    assert main(["profile", "show", str(broken)]) == 1
    assert str(broken) in capsys.readouterr().err
