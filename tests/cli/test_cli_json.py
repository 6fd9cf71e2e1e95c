"""`--json` on every command that prints data: each run on the bundled BorealTC sample and
its output parsed in its documented shape (docs/cli.md): JSON lines for listings, one JSON
document otherwise. A walk of the parser checks that no command with --json goes untested."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from conftest import SAMPLE, ingest_cli

from terrainlog.cli import build_parser, main
from terrainlog.cli.common import json_text
from terrainlog.labels.taxonomy import BUILTIN_TAXONOMY

LINES, DOC = "lines", "document"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The sample ingested, a window dataset (split window-wise so every class is scored)
    and one run trained on it; the ids the commands take."""
    root = tmp_path_factory.mktemp("cli-json") / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    s = ["--store", str(root)]
    create = ["dataset", "create", "w", "--segments", "window", "--channels", "imu"]
    filters = ["--filter", "channels has imu", "--split", "segment", "--folds", "2"]
    assert main([*create, *filters, *s, "--no-progress"]) == 0
    train = ["train", "--dataset", "w@1", "--pipeline", "alof-adaboost"]
    assert main([*train, "--param", "n_estimators=5", *s, "--json", "--no-progress"]) == 0
    return {"root": str(root), "run": _last_run(root)}


def _last_run(root: Path) -> str:
    from terrainlog.store import Store

    runs = Store.open(root).runs.read().to_pylist()
    return str(max(runs, key=lambda r: r["created_at"])["run_id"])


def _parse(out: str, shape: str) -> Any:
    if shape == DOC:
        return json.loads(out)
    lines = out.splitlines()
    return [json.loads(line) for line in lines]


def _run(argv: list[str], shape: str, capsys: pytest.CaptureFixture[str], code: int = 0) -> Any:
    assert main([*argv, "--json"]) == code, capsys.readouterr().err
    return _parse(capsys.readouterr().out, shape)


# (command words, further arguments with {root}, {run}, {log}, {tmp} filled in, shape)
CASES: list[tuple[tuple[str, ...], list[str], str]] = [
    (("logs",), ["--store", "{root}"], LINES),
    (("show",), ["ICE/11", "--store", "{root}"], DOC),
    (("segments",), ["--log", "ICE/11", "--store", "{root}"], LINES),
    (("segment",), ["--kind", "window", "--log", "ICE/11", "--store", "{root}"], DOC),
    (("labels", "list"), ["--log", "ICE/11", "--store", "{root}"], LINES),
    (("labels", "list"), ["--counts", "--store", "{root}"], LINES),
    (("labels", "history"), ["{segment}", "--store", "{root}"], LINES),
    (("labels", "taxonomy", "list"), ["--store", "{root}"], DOC),
    (("labels", "export"), ["-o", "{tmp}/labels.csv", "--store", "{root}"], DOC),
    (("dataset", "list"), ["--store", "{root}"], LINES),
    (("dataset", "show"), ["w@1", "--store", "{root}"], DOC),
    (("dataset", "diff"), ["w@1", "w@1", "--store", "{root}"], DOC),
    (("pipelines",), [], LINES),
    (("runs",), ["--store", "{root}"], LINES),
    (("evaluate",), ["{run}", "--store", "{root}"], DOC),
    (("report",), ["{run}", "--out", "{tmp}/report", "--store", "{root}"], DOC),
    (("models", "list"), ["--store", "{root}"], LINES),
    (("store", "verify"), ["--store", "{root}"], DOC),
    (("store", "log"), ["--store", "{root}"], LINES),
    (("profile", "list"), [], LINES),
    (("profile", "show"), ["husky-borealtc"], DOC),
    (("profile", "check"), ["husky-borealtc"], DOC),
    (("labels", "taxonomy"), ["--check", "{taxonomy}", "--store", "{root}"], DOC),
    (("labels", "agreement"), ["--store", "{root}"], DOC),
]

# Commands that change the store (or run long): run in the tests below, on copies.
WRITERS = {
    ("ingest",),
    ("train",),
    ("predict",),
    ("dataset", "create"),
    ("dataset", "tag"),
    ("labels", "add"),
    ("labels", "clear"),
    ("labels", "import"),
    ("labels", "taxonomy", "add"),
    # tests/cli/test_labels_review_cli.py (the sample has no disagreement nor span)
    ("labels", "disagreements"),
    ("labels", "span"),
    ("labels", "span-undo"),
    ("labels", "spans"),
    ("models", "show"),
    ("models", "promote"),
    ("models", "rollback"),
    ("retrain",),
    ("ablation",),
    ("simulate",),
    ("store", "optimize"),  # tests/store's maintenance tests
    ("export", "foxglove"),  # tests/normalized's Foxglove export tests
}


def _fill(args: list[str], store: dict[str, str], tmp: Path) -> list[str]:
    from terrainlog.store import Store

    segment = sorted(
        r["segment_id"] for r in Store.open(store["root"]).segments_table().to_pylist()
    )[0]
    values = {"root": store["root"], "run": store["run"], "tmp": str(tmp), "segment": segment}
    values["taxonomy"] = str(BUILTIN_TAXONOMY)
    return [a.format(**values) for a in args]


@pytest.mark.parametrize(("words", "args", "shape"), CASES, ids=lambda v: str(v))
def test_json_output_parses_in_its_shape(
    words: tuple[str, ...],
    args: list[str],
    shape: str,
    store: dict[str, str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    parsed = _run([*words, *_fill(args, store, tmp_path)], shape, capsys)
    if shape == LINES:
        assert isinstance(parsed, list)
        assert all(isinstance(row, dict) for row in parsed)
        if words not in {("models", "list")}:  # the sample store has no model
            assert parsed, words
    else:
        assert isinstance(parsed, dict | list) and parsed, words


def test_every_command_with_json_is_tested() -> None:
    """A command that gains --json must gain a case here (or in the writers' tests)."""

    def walk(parser: argparse.ArgumentParser, words: tuple[str, ...]) -> list[Any]:
        found = []
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    found += walk(child, (*words, name))
        has_json = any("--json" in a.option_strings for a in parser._actions)
        return found or [(words, has_json)]

    leaves = dict(walk(build_parser(), ()))
    with_json = {w for w, has in leaves.items() if has}
    tested = {words for words, _a, _s in CASES} | WRITERS
    assert with_json <= tested, with_json - tested
    # the data commands the issue named, and every listing, have --json
    for words in [("show",), ("profile", "list"), ("evaluate",), ("store", "verify")]:
        assert words in with_json
    without = {w for w, has in leaves.items() if not has}
    assert without <= {("label",), ("profile", "reference")}, without


def test_show_json_and_counts_json_agree_with_the_text(
    store: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    s = ["--store", store["root"]]
    log = _run(["show", "ICE/11", *s], DOC, capsys)
    assert log["name"] == "ICE/11" and log["sample_count"] == 1693 and log["rate_hz"] == 100
    fields = log["channels"]["wheels"]["fields"]
    assert {"name": "left.linear_speed", "unit": "m/s"} in fields
    counts = _run(["labels", "list", "--counts", *s], LINES, capsys)
    assert main(["labels", "list", *s]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[-1] == f"{sum(c['segments'] for c in counts)} labelled segments (rule latest)"
    assert {c["label"] for c in counts} >= {"ice", "snow", "asphalt"}


def test_store_verify_json_is_one_document_with_zero_faults(
    store: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    result = _run(["store", "verify", "--store", store["root"]], DOC, capsys)
    assert result["faults"] == []
    assert result["rows"]["logs"] == 6 and result["rows"]["segments"] > 0
    assert main(["store", "verify", "--store", store["root"]]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith(f"{store['root']}: 0 faults (6 logs, ")


def test_evaluate_json_matches_the_run(
    store: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    result = _run(["evaluate", store["run"], "--store", store["root"]], DOC, capsys)
    (run,) = result["runs"]
    assert run["run_id"] == store["run"] and run["dataset"] == "w@1"
    assert 0.0 <= run["accuracy"] <= 1.0 and run["pipeline"] == "alof-adaboost"
    assert result["datasets"] == ["w@1"]
    # one shape per key across commands: the engine's record, the untestable parts' objects
    (listed,) = _run(["runs", "--store", store["root"]], LINES, capsys)
    assert run["engine"] == listed["engine"] == {"name": "local", "address": "local", "workers": 1}
    assert run["untestable"] == [] == json.loads(listed["metrics"]).get("untestable", [])


def test_every_timestamp_is_iso_8601(
    store: dict[str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One encoder for every --json output: datetimes with their "T", paths as text."""
    from datetime import UTC, date, datetime

    when = datetime(2026, 12, 23, 23, 44, 25, 245678, tzinfo=UTC)
    assert json.loads(json_text({"t": when, "d": date(2026, 1, 2), "p": tmp_path})) == {
        "t": "2026-12-23T23:44:25.245678+00:00",
        "d": "2026-01-02",
        "p": str(tmp_path),
    }
    s = ["--store", store["root"]]
    (run,) = _run(["runs", *s], LINES, capsys)
    segment = _fill(["{segment}"], store, tmp_path)[0]
    events = _run(["labels", "history", segment, *s], LINES, capsys)
    versions = _run(["store", "log", *s], LINES, capsys)
    stamps = [run["created_at"], *(e["time"] for e in events), *(v["time"] for v in versions)]
    assert stamps and all("T" in t and " " not in t for t in stamps), stamps
    assert all(datetime.fromisoformat(t).tzinfo is not None for t in stamps)


def test_profile_check_json_says_invalid_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: x\nformat: nope\nrobot: 3\n")
    result = _run(["profile", "check", str(broken)], DOC, capsys, code=1)
    assert result["valid"] is False and result["file"] == str(broken)
    assert result["problems"] and all({"field", "problem"} == set(p) for p in result["problems"])
    missing = _run(["profile", "check", str(tmp_path / "nope.yaml")], DOC, capsys, code=1)
    (problem,) = missing["problems"]
    assert problem["problem"].startswith("no such profile")
    assert main(["profile", "check", str(tmp_path / "nope.yaml")]) == 1
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"terrainlog: error: {tmp_path / 'nope.yaml'}: no such profile")


def test_writers_json_on_a_copy(
    store: dict[str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "copy"
    shutil.copytree(store["root"], root)
    s = ["--store", str(root)]
    again = _run(["ingest", str(SAMPLE / "ICE"), "--profile", "husky-borealtc", *s], DOC, capsys)
    assert [o["status"] for o in again] == ["unchanged"]
    made = _run(["dataset", "create", "w", "--segments", "window", "--channels", "imu",
                 "--filter", "channels has imu", "--split", "segment", "--folds", "2", *s],
                DOC, capsys)  # fmt: skip
    assert made["created"] is False and made["name"] == "w"
    tag = _run(["dataset", "tag", "w@1", "first", *s], DOC, capsys)
    assert tag == {"name": "w", "tag": "first", "version": 1, "previous": None}
    predicted = _run(["predict", "--run", store["run"], "ICE/11", *s, "--no-progress"], DOC, capsys)
    assert predicted["labelled"] > 0
    segment = _fill(["{segment}"], {"root": str(root), "run": ""}, tmp_path)[0]
    added = _run(["labels", "add", "snow", segment, "--author", "t", *s], DOC, capsys)
    assert added["appended"] == 1 and added["label"] == "snow"
    cleared = _run(["labels", "clear", segment, "--author", "t", *s], DOC, capsys)
    assert cleared["appended"] == 1 and cleared["label"] is None
    exported = tmp_path / "l.csv"
    assert main(["labels", "export", "-o", str(exported), *s]) == 0
    capsys.readouterr()
    imported = _run(["labels", "import", str(exported), "--dry-run", *s], DOC, capsys)
    assert imported["dry_run"] is True and imported["events"] > 0
    promoted = _run(["models", "promote", "m", store["run"], "--create", *s], DOC, capsys)
    assert promoted["name"] == "m" and promoted["run_id"] == store["run"]
    assert "T" in promoted["time"] and " " not in promoted["time"]
    shown = _run(["models", "show", "m", *s], LINES, capsys)
    assert [row["type"] for row in shown] == ["event"]
    terrains = _run(
        ["labels", "taxonomy", "add", "peat_bog", "--class", "deformable", *s], DOC, capsys
    )
    assert terrains["added"] == {"peat_bog": "deformable"} and terrains["changed"] is True
    again = _run(["labels", "taxonomy", "add", "peat_bog", *s], DOC, capsys)
    assert again["present"] == {"peat_bog": "deformable"} and again["changed"] is False
    installed = _run(["labels", "taxonomy", "--set", terrains["path"], *s], DOC, capsys)
    assert installed["valid"] is True and installed["terrains"]["peat_bog"] == "deformable"
    assert installed["installed"] == terrains["path"]
    # train --json: the engine and the untestable parts in the shapes evaluate gives
    train = ["train", "--dataset", "w@1", "--pipeline", "alof-adaboost", "--param"]
    trained = _run([*train, "n_estimators=3", *s, "--no-progress"], DOC, capsys)
    assert trained["engine"] == {"name": "local", "address": "local", "workers": 1}
    assert trained["untestable"] == [] and "engine_record" not in trained


def test_an_unexpected_failure_is_one_line(
    store: dict[str, str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A failure no command foresaw (here: a report folder under a regular file) is one line
    and exit 1; TERRAINLOG_DEBUG=1 lets its traceback through instead."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    argv = ["report", store["run"], "--out", str(blocker / "report"), "--store", store["root"]]
    monkeypatch.delenv("TERRAINLOG_DEBUG", raising=False)
    assert main(argv) == 1
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("terrainlog: error: unexpected ") and str(blocker) in line
    monkeypatch.setenv("TERRAINLOG_DEBUG", "1")
    with pytest.raises(OSError):
        main(argv)
