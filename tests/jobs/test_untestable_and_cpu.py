"""What a new user reads about a class with one run and about the fit's time, on a store of
SYNTHETIC BorealTC-layout CSV runs (csv_runs.py: snow in one run of seven).

Proves: `dataset create` warns naming the option train takes (`--allow-untestable`), train
refuses without it and with it says on its result line that snow was left out and that
macro-F1 averages the other two classes; evaluate and report say both too. Each run records
the CPU seconds of its fold fits beside their wall seconds (also when the folds run in a
pool of worker processes); evaluate and report show both, and a run recorded before CPU time
was still reads (shown as "-" / "CPU not recorded").
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from csv_runs import csv_store

from terrainlog.cli import main
from terrainlog.engine import LocalEngine
from terrainlog.jobs.report import compare, load_runs
from terrainlog.jobs.train import CPU_KEY, train
from terrainlog.store import Store

FAST = ["--param", "n_estimators=20"]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return csv_store(tmp_path_factory.mktemp("untestable-cpu"))


def _cli(*argv: object) -> int:
    return main([str(a) for a in argv])


def _row(store: Store, run_id: str) -> dict[str, object]:
    return next(r for r in store.runs.read().to_pylist() if r["run_id"] == run_id)


def test_one_run_of_a_class_from_create_to_report(
    store: Store, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = store.root
    argv = ["dataset", "create", "w", "--segments", "window", "--channels", "imu"]
    assert _cli(*argv, "--folds", "3", "--store", root) == 0
    err = capsys.readouterr().err
    warning = next(line for line in err.splitlines() if "class snow" in line)
    assert "has 1 run (SNOW/06), fewer than the 3 folds" in warning
    assert "`terrainlog train` refuses this split unless given --allow-untestable" in warning

    train_argv = ["train", "--dataset", "w@1", "--pipeline", "alof-adaboost", *FAST]
    assert _cli(*train_argv, "--store", root) == 1
    assert "--allow-untestable" in capsys.readouterr().err

    assert _cli(*train_argv, "--allow-untestable", "--store", root) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    found = re.fullmatch(
        r"run (\w+): alof-adaboost on w@1: accuracy [01]\.\d{3}, macro-F1 ([01]\.\d{3}) over 2 "
        r"of 3 classes \(snow not scored\) \(out-of-fold\), fit (\d+\.\d) s \(CPU (\d+\.\d) s\); "
        r"left out, untestable: fold (\d): class snow \((\d+) segments of SNOW/06\)",
        line,
    )
    assert found, line
    run_id = found[1]
    row = _row(store, run_id)
    metrics = json.loads(str(row["metrics"]))
    per_class = {c["label"]: c for c in metrics["per_class"]}
    assert per_class["snow"]["support"] == 0
    scored_f1 = [per_class[c]["f1"] for c in ("asphalt", "ice")]
    assert metrics["macro_f1"] == pytest.approx(sum(scored_f1) / 2)  # snow is not averaged
    assert found[2] == f"{metrics['macro_f1']:.3f}"
    assert metrics[CPU_KEY] > 0 and f"{metrics[CPU_KEY]:.1f}" == found[4]
    assert f"{row['fit_seconds']:.1f}" == found[3]

    assert _cli("evaluate", run_id, "--store", root) == 0
    shown = capsys.readouterr().out.splitlines()
    assert shown[1].endswith("fold acc (mean ± sd)    fit s    cpu s")
    values = shown[2].split()
    assert values[0] == run_id and values[-2:] == [found[3], found[4]]
    assert f"{run_id}: macro-F1 over 2 of 3 classes (snow not scored)" in shown
    assert "fit s / cpu s: the folds' fits in wall / CPU seconds" in shown[3]

    assert _cli("report", run_id, "--out", tmp_path / "r", "--store", root) == 0
    capsys.readouterr()
    md = (tmp_path / "r" / "report.md").read_text()
    html = (tmp_path / "r" / "report.html").read_text()
    assert f"macro-F1 {found[2]} over 2 of 3 classes (snow not scored) (" in md
    assert f"fit {found[3]} s wall, CPU {found[4]} s" in md
    assert f"{run_id}: macro-F1 over 2 of 3 classes (snow not scored)" in md
    assert "Left out: untestable, not scored: fold" in md
    assert "over 2 of 3 classes (snow not scored)" in html and f"CPU {found[4]} s" in html


def test_cpu_time_of_folds_fitted_in_worker_processes(store: Store) -> None:
    engine = LocalEngine(2)
    try:
        result = train(
            store,
            "imu@1",
            "alof-adaboost",
            {"n_estimators": "20"},
            allow_untestable=True,
            engine=engine,
        )
    finally:
        engine.close()
    assert result.engine is not None and result.engine["workers"] == 2
    assert result.fit_cpu_seconds > 0  # measured in the workers, where the fits ran
    recorded = json.loads(str(_row(store, result.run_id)["metrics"]))[CPU_KEY]
    assert recorded == pytest.approx(result.fit_cpu_seconds)


def test_a_run_recorded_before_cpu_time_still_reads(store: Store, tmp_path: Path) -> None:
    result = train(store, "imu@1", "alof-adaboost", {"n_estimators": "20"}, allow_untestable=True)
    old = dict(_row(store, result.run_id))
    metrics = json.loads(str(old["metrics"]))
    del metrics[CPU_KEY]
    old.update(run_id="0ld0ld0ld0ld", metrics=json.dumps(metrics))
    store.runs.append([old], "a run as recorded before CPU time was")
    new, older = load_runs(store, [result.run_id, "0ld0ld0ld0ld"])
    assert new.fit_cpu_seconds == pytest.approx(result.fit_cpu_seconds)
    assert older.fit_cpu_seconds is None and older.fit_text.endswith("CPU not recorded")
    table = compare([new, older]).splitlines()
    assert table[3].split()[0] == "0ld0ld0ld0ld" and table[3].split()[-1] == "-"
    assert table[2].split()[-1] == f"{result.fit_cpu_seconds:.1f}"
