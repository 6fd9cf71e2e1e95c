"""`terrainlog retrain` and `terrainlog models` on a real store (SYNTHETIC CSV runs): nothing
to do, new labels, worse, tied and better challengers, rollback, reports, bad configs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from conftest import snapshot
from retrain_helpers import (
    BAD,
    GOOD,
    GOOD_TOO,
    relabel,
    retrain_store,
    table_versions,
    write_config,
)

from terrainlog.cli import main
from terrainlog.datasets.catalog import Catalog
from terrainlog.retrain import ConfigError, RetrainTables, load_config, retrain
from terrainlog.retrain.lock import LOCK_NAME
from terrainlog.store import Store


def _retrain(root: Path, config: Path) -> dict:  # type: ignore[type-arg]
    outcome = retrain(Store.open(root), load_config(config))
    return outcome.as_json()


def _suggestions(root: Path, run_id: str) -> int:
    labels = Store.open(root).labels.read(columns=["origin"]).column("origin").to_pylist()
    return labels.count(f"model:{run_id}")


@pytest.fixture
def store(tmp_path: Path) -> Path:
    return retrain_store(tmp_path)


def test_first_retrain_promotes_reports_and_suggests(store: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    out = _retrain(store, config)
    assert out["did_work"] and out["decision"] == "first" and out["dataset"] == "terrain@1"
    run = out["current_run"]
    tables = RetrainTables(Store.open(store))
    event = tables.current("terrain")
    assert event is not None and event.run_id == run and event.action == "promote"
    [record] = tables.records_of("terrain")
    assert record["challenger_run"] == run and record["champion_run"] is None
    assert "no current model" in record["reason"]
    # the promoted model labelled every whole window as suggestions with confidences
    assert out["predicted"] == _suggestions(store, run) > 0
    report = Path(out["report"])
    md = (report / "report.md").read_text()
    assert "Decision: first" in md and "asphalt" in md and "new logs: ASPHALT/00" in md
    assert "<svg" in (report / "report.html").read_text()
    assert (report / "runs" / "report.html").is_file()


def test_nothing_to_do_writes_nothing(store: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    _retrain(store, config)
    versions, files = table_versions(store), snapshot(store)
    out = _retrain(store, config)
    assert not out["did_work"] and out["message"].startswith("nothing to do: no table moved")
    assert table_versions(store) == versions
    after = snapshot(store)
    after.pop(LOCK_NAME), files.pop(LOCK_NAME)  # the lock file says who holds it, and is empty
    assert after == files


def test_moved_tables_with_the_same_selection_are_nothing_to_do(
    store: Path, tmp_path: Path
) -> None:
    config = write_config(
        tmp_path / "retrain.yaml",
        [GOOD],
        dataset={
            "segments": "window",
            "folds": 2,
            "channels": ["imu"],
            "filters": ["label != snow"],
        },
    )
    _retrain(store, config)
    versions = table_versions(store)
    # a label on a segment the recipe filters out moves the labels table, not the selection
    snow = [
        s
        for s in Store.open(store).segments_table().to_pylist()
        if s["label"] == "snow" and s["kind"] == "window"
    ]
    from terrainlog.labels.events import LabelEvent, append_events

    event = LabelEvent(segment_id=snow[0]["segment_id"], label="snow", author="bo", origin="human")
    append_events(Store.open(store), [event])
    moved = table_versions(store)
    out = _retrain(store, config)
    assert not out["did_work"] and "selects the same segments" in out["message"]
    assert table_versions(store) == moved != versions


def test_new_labels_make_a_new_version_and_run(store: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    first = _retrain(store, config)
    relabel(store, 2)
    out = _retrain(store, config)
    assert out["did_work"] and out["dataset"] == "terrain@2"
    [candidate] = out["candidates"]
    assert candidate["run_id"] != first["current_run"] and not candidate["reused"]
    # the champion's configuration is the only candidate: no challenger, its refit is current
    assert out["decision"] == "refreshed" and "no challenger" in out["message"]
    records = RetrainTables(Store.open(store)).records_of("terrain")
    assert [r["dataset"] for r in records] == ["terrain@1", "terrain@2"]
    changes = json.loads(records[-1]["changes"])
    assert changes["relabelled"] == 2 and changes["previous"] == "terrain@1"
    assert changes["labels"]["asphalt"]["after"] == changes["labels"]["asphalt"]["before"] - 2


def test_worse_and_tied_challengers_keep_the_champion(store: Path, tmp_path: Path) -> None:
    first = _retrain(store, write_config(tmp_path / "a.yaml", [GOOD]))
    champion = first["current_run"]
    out = _retrain(store, write_config(tmp_path / "b.yaml", [GOOD, BAD, GOOD_TOO]))
    assert out["did_work"] and out["decision"] == "kept", out["message"]
    scores = {json.dumps(c["params"], sort_keys=True): c["score"] for c in out["candidates"]}
    good, bad, good_too = (
        scores[json.dumps({k: str(v) for k, v in c["params"].items()}, sort_keys=True)]
        for c in (GOOD, BAD, GOOD_TOO)
    )
    assert bad < good and good_too == good  # a worse one and a tie (same folds)
    assert out["current_run"] == champion
    event = RetrainTables(Store.open(store)).current("terrain")
    assert event is not None and event.run_id == champion and event.seq == 1
    assert "does not beat" in out["message"]


def test_a_better_challenger_is_promoted_and_rolled_back(
    store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    worse = _retrain(store, write_config(tmp_path / "a.yaml", [BAD]))["current_run"]
    out = _retrain(store, write_config(tmp_path / "b.yaml", [BAD, GOOD]))
    assert out["decision"] == "promoted" and "beats the champion" in out["message"]
    better = out["current_run"]
    assert better != worse and out["previous_run"] == worse
    assert _suggestions(store, better) == out["predicted"] > 0
    record = RetrainTables(Store.open(store)).records_of("terrain")[-1]
    assert record["challenger_score"] > record["champion_score"] + record["margin"]
    capsys.readouterr()
    assert main(["models", "rollback", "terrain", "--store", str(store), "--author", "ann"]) == 0
    assert f"rolled back to run {worse} (was {better})" in capsys.readouterr().out
    tables = RetrainTables(Store.open(store))
    event = tables.current("terrain")
    assert event is not None and (event.action, event.run_id, event.author) == (
        "rollback",
        worse,
        "ann",
    )
    assert [e.action for e in tables.events_of("terrain")] == ["promote", "promote", "rollback"]
    assert main(["models", "list", "--store", str(store), "--json"]) == 0
    [listed] = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert listed["run_id"] == worse and listed["action"] == "rollback"
    # the rolled-back-to run is the champion of the next retrain: the better one wins again
    relabel(store, 1)
    again = _retrain(store, write_config(tmp_path / "b.yaml", [BAD, GOOD]))
    assert again["decision"] == "promoted" and again["previous_run"] == worse


def test_manual_promotion_is_an_event(store: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    first = _retrain(store, write_config(tmp_path / "a.yaml", [GOOD, BAD]))
    other = next(c["run_id"] for c in first["candidates"] if c["run_id"] != first["current_run"])
    argv = ["models", "promote", "terrain", other[:6], "--reason", "field test", "--store"]
    assert main([*argv, str(store)]) == 0
    event = RetrainTables(Store.open(store)).current("terrain")
    assert event is not None and (event.run_id, event.reason) == (other, "field test")
    capsys.readouterr()
    assert main(["models", "show", "terrain", "--store", str(store)]) == 0
    shown = capsys.readouterr().out
    assert "model terrain: 2 events, 1 retrain\n" in shown and "field test" in shown


def test_models_errors_name_the_problem(store: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["models", "show", "nope", "--store", str(store)]) == 1
    assert "no model named 'nope'" in capsys.readouterr().err
    assert main(["models", "promote", "terrain", "zzz", "--store", str(store)]) == 1
    assert "0 runs match 'zzz'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("name: t\ndataset: {segments: window}\ncandidates: [nope]\n", "unknown pipeline 'nope'"),
        (
            "name: t\ndataset: {segments: window}\ncandidates: [minirocket]\nspeed: 3\n",
            "unknown key speed",
        ),
        (
            "name: t\ndataset: {segments: window}\ncandidates:\n - pipeline: minirocket\n"
            "   params: {kernels: 3}\n",
            "has no parameter 'kernels'",
        ),
        (
            "name: t\ndataset: {segments: window}\ncandidates: [minirocket]\n"
            "promotion: {margin: -1}\n",
            "promotion.margin",
        ),
        (
            "name: t\ndataset: {segments: window}\ncandidates:\n - pipeline: minirocket\n"
            "   calibrate: platt\n",
            ".calibrate: expected one of none, temperature, isotonic",
        ),
        (
            "name: t\ndataset: {segments: window}\ncandidates:\n - pipeline: minirocket\n"
            "   select_channels: sideways\n",
            ".select_channels: expected one of none, forward, backward",
        ),
        (
            "name: t\ndataset: {segments: window}\ncandidates:\n - pipeline: minirocket\n"
            "   select_channels: forward\n   select_folds: 1\n",
            ".select_folds: expected at least 2",
        ),
        ("name: [t\n", "not valid YAML"),
    ],
)
def test_bad_configs_are_refused_naming_the_file(
    store: Path, tmp_path: Path, text: str, problem: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "retrain.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=problem):
        load_config(path)
    versions = table_versions(store)
    assert main(["retrain", "--config", str(path), "--store", str(store)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"terrainlog: error: {path}") and problem in err
    assert table_versions(store) == versions


def test_a_calibrated_candidate_trains_calibrated_and_is_not_an_uncalibrated_one(
    store: Path, tmp_path: Path
) -> None:
    dataset = {"segments": "window", "folds": 3, "channels": ["imu"]}
    calibrated = write_config(
        tmp_path / "c.yaml", [{**GOOD, "calibrate": "isotonic"}], dataset=dataset
    )
    out = _retrain(store, calibrated)
    [scored] = out["candidates"]
    assert scored["calibrate"] == "isotonic"
    runs = {r["run_id"]: r for r in Store.open(store).runs.read().to_pylist()}
    assert json.loads(runs[scored["run_id"]]["metrics"])["calibration"]["method"] == "isotonic"
    # the same pipeline uncalibrated is another candidate: trained, not the calibrated run reused
    plain = _retrain(store, write_config(tmp_path / "p.yaml", [GOOD], dataset=dataset))
    [again] = plain["candidates"]
    assert again["calibrate"] == "none" and again["run_id"] != scored["run_id"]
    assert "calibration" not in json.loads(
        {r["run_id"]: r for r in Store.open(store).runs.read().to_pylist()}[again["run_id"]][
            "metrics"
        ]
    )


def test_a_candidate_that_selects_channels_trains_on_the_groups_its_inner_folds_chose(
    store: Path, tmp_path: Path
) -> None:
    """The wheels of these runs are constant: a candidate with `select_channels` keeps the
    IMU and drops them; its run is reused for the same candidate, not for a plain one."""
    dataset = {"segments": "window", "folds": 2, "channels": ["imu", "wheels"]}
    selecting = {**GOOD, "select_channels": "forward", "select_folds": 2}
    out = _retrain(store, write_config(tmp_path / "s.yaml", [selecting], dataset=dataset))
    [scored] = out["candidates"]
    assert scored["select_channels"] == "forward" and scored["run_id"] is not None
    runs = {r["run_id"]: r for r in Store.open(store).runs.read().to_pylist()}
    selection = json.loads(runs[scored["run_id"]]["metrics"])["channel_selection"]
    assert selection["method"] == "forward" and selection["inner_folds"] == 2
    assert selection["final"]["groups"] == ["imu"] and "wheels" in selection["final"]["dropped"]
    again = _retrain(store, write_config(tmp_path / "s2.yaml", [selecting], dataset=dataset))
    assert again["did_work"] is False or again["candidates"][0]["run_id"] == scored["run_id"]
    plain = _retrain(store, write_config(tmp_path / "p.yaml", [GOOD], dataset=dataset))
    [other] = plain["candidates"]
    assert other["select_channels"] == "none" and other["run_id"] != scored["run_id"]


def test_a_failed_retrain_keeps_the_model_and_runs_the_hook(store: Path, tmp_path: Path) -> None:
    first = _retrain(store, write_config(tmp_path / "a.yaml", [GOOD]))
    marker = tmp_path / "failed.txt"
    hooks = {"on_failure": f'echo "$TERRAINLOG_RETRAIN_ERROR" > {marker}'}
    # a channel the logs lack: the dataset cannot be made
    bad = write_config(
        tmp_path / "b.yaml",
        [GOOD],
        hooks=hooks,
        dataset={"segments": "window", "folds": 2, "channels": ["wrench"]},
    )
    assert main(["retrain", "--config", str(bad), "--store", str(store)]) == 1
    assert "wrench" in marker.read_text()
    tables = RetrainTables(Store.open(store))
    event = tables.current("terrain")
    assert event is not None and event.run_id == first["current_run"]
    assert tables.failures_of("terrain") == []  # it recorded no version: nothing to keep


def test_a_promotion_runs_its_hook(store: Path, tmp_path: Path) -> None:
    marker = tmp_path / "promoted.txt"
    hook = f'echo "$TERRAINLOG_RETRAIN_DECISION $TERRAINLOG_RETRAIN_RUN" > {marker}'
    out = _retrain(store, write_config(tmp_path / "a.yaml", [GOOD], hooks={"on_promotion": hook}))
    assert marker.read_text().split() == ["first", out["current_run"]]


def test_a_config_without_folds_fits_them_to_the_groups(
    store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No `dataset.folds` and 4 runs: 4 folds (one per run) and a note, as `dataset create`
    without --folds gives, not the error of 4 groups that cannot fill 5 folds."""
    config = write_config(tmp_path / "retrain.yaml", [GOOD])
    raw = yaml.safe_load(config.read_text())
    del raw["dataset"]["folds"]
    raw["dataset"]["filters"] = ["terrain in {asphalt, ice}"]
    raw["predict"] = False
    config.write_text(yaml.safe_dump(raw))
    assert (
        load_config(config).fit_folds
        and not load_config(write_config(tmp_path / "given.yaml", [GOOD])).fit_folds
    )
    assert main(["retrain", "--config", str(config), "--store", str(store), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["decision"] == "first" and out["reason"].startswith("no current model")
    (note,) = out["notes"]
    assert note.startswith("4 folds, one per run") and "dataset.folds: N" in note, note
    assert "--folds" not in note and f"note: {note}" in captured.err
    made = Catalog(Store.open(store)).resolve(out["dataset"])
    assert made.spec.folds == 4 and made.counts["groups"] == 4
    # nothing moved: nothing to do, with its reason in the JSON too
    assert main(["retrain", "--config", str(config), "--store", str(store), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert not again["did_work"] and again["reason"].startswith("no table moved")
