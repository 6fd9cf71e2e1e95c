"""The command line: help on every subcommand, JSON output, exit codes."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ingest_cli

from terrainlog.cli import main

SUBCOMMANDS = [
    ["ingest"],
    ["logs"],
    ["show"],
    ["segment"],
    ["segments"],
    ["simulate"],
    ["labels"],
    ["labels", "import"],
    ["labels", "export"],
    ["dataset"],
    ["dataset", "create"],
    ["dataset", "show"],
    ["dataset", "diff"],
    ["store"],
    ["store", "verify"],
    ["store", "log"],
    ["label"],
    ["labels", "add"],
    ["labels", "list"],
    ["labels", "taxonomy"],
    ["dataset", "list"],
    ["dataset", "tag"],
    ["pipelines"],
    ["train"],
    ["evaluate"],
    ["report"],
    ["predict"],
    ["profile"],
    ["profile", "check"],
    ["profile", "list"],
    ["profile", "show"],
    ["models", "promote"],
]


@pytest.mark.parametrize("words", SUBCOMMANDS)
def test_every_subcommand_has_help(words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([*words, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: terrainlog {' '.join(words)}")


def test_console_script_runs() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "terrainlog.cli", "--version"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.startswith("terrainlog ")


def test_ingest_json_then_logs_json_then_show(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = str(tmp_path / "store")
    assert (
        main(
            [
                "ingest",
                str(sample_dir / "ICE"),
                str(sample_dir / "MIXED"),
                "--profile",
                "husky-borealtc",
                "--store",
                store,
                "--json",
                "--jobs",
                "2",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert {o["name"]: o["status"] for o in summary} == {
        "ICE/11": "ingested",
        "MIXED/00": "ingested",
    }
    ice = next(o for o in summary if o["name"] == "ICE/11")
    assert ice["channels"] == ["imu", "wheels", "travel"] and ice["samples"] == 1693

    assert main(["logs", "--store", store, "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["name"] for r in rows] == ["ICE/11", "MIXED/00"]
    assert rows[0]["terrain"] == "ice"

    assert main(["show", rows[0]["log_id"][:6], "--store", store]) == 0
    out = capsys.readouterr().out
    assert "clock: 1693 samples at 100 Hz" in out
    assert "left.linear_speed [m/s]" in out


def test_logs_on_a_missing_store_fails_clearly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["logs", "--store", str(tmp_path / "nowhere")]) == 1
    assert "not a terrainlog store" in capsys.readouterr().err


def test_unknown_profile_and_bad_paths(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "store"
    assert ingest_cli(str(sample_dir), "--profile", "no-such-robot", "--store", str(store)) == 1
    assert (
        "no such profile; builtin profiles: husky-borealtc, ros2-generic" in capsys.readouterr().err
    )
    stray = tmp_path / "notes.txt"
    stray.write_text("hello")
    assert (
        ingest_cli(
            str(stray),
            str(sample_dir / "ICE"),
            "--profile",
            "husky-borealtc",
            "--store",
            str(store),
        )
        == 1
    )
    captured = capsys.readouterr()
    assert (
        f"FAILED notes.txt: {stray}: file name matches none of the profile's patterns"
        in captured.err
    )
    assert "1 ingested, 0 unchanged, 1 failed" in captured.out
    assert (
        ingest_cli(str(tmp_path / "absent"), "--profile", "husky-borealtc", "--store", str(store))
        == 1
    )
    assert "no such file or folder" in capsys.readouterr().err


def test_every_command_is_documented_by_its_handler() -> None:
    """Each command's help line is its handler's docstring, so no command lacks one."""
    from terrainlog.cli import build_parser

    def walk(parser: argparse.ArgumentParser, words: list[str]) -> list[list[str]]:
        found = []
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    found += walk(child, [*words, name])
        return found or [words]

    leaves = walk(build_parser(), [])
    assert len(leaves) >= 29
    for words in leaves:
        parser = build_parser()
        for word in words:
            sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            parser = sub.choices[word]
        handler = parser.get_default("handler")
        assert handler is not None, words
        assert handler.__doc__ and parser.description, words


def test_train_list_and_pipelines_name_every_registered_pipeline(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from terrainlog.models.registry import pipeline_names, pipeline_params

    with pytest.raises(SystemExit) as info:
        main(["train", "--list"])
    assert info.value.code == 0
    listed = capsys.readouterr().out
    assert main(["pipelines"]) == 0
    assert capsys.readouterr().out == listed
    assert [line.split()[0] for line in listed.splitlines()[: len(pipeline_names())]] == (
        pipeline_names()
    )
    for name in pipeline_names():
        assert main(["pipelines", name]) == 0
        full = capsys.readouterr().out
        assert full.startswith(f"{name}\n") and "channels:" in full
        for param in pipeline_params(name):
            assert f"    {param}: " in full
    assert main(["pipelines", "--json"]) == 0
    described = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [p["name"] for p in described] == pipeline_names()
    assert main(["pipelines", "no-such-pipeline"]) == 1
    assert "unknown pipeline 'no-such-pipeline'" in capsys.readouterr().err


def test_a_closed_output_pipe_ends_quietly(tmp_path: Path, sample_dir: Path) -> None:
    store = tmp_path / "store"
    assert ingest_cli(str(sample_dir), "--profile", "husky-borealtc", "--store", str(store)) == 0
    script = (
        f"{sys.executable} -m terrainlog segments --store {store} | head -n 1; "
        "echo status=${PIPESTATUS[0]}"
    )
    done = subprocess.run(
        ["bash", "-c", script], check=True, capture_output=True, text=True, timeout=120
    )
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr
    first, status = done.stdout.splitlines()
    assert len(first.split()) >= 4  # one segment line came through
    assert status == "status=141"  # what a shell reports for SIGPIPE, as `yes | head` does


def test_a_csv_file_no_pattern_matches_is_named_not_dropped_silently(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    src = tmp_path / "SNOW"
    shutil.copytree(sample_dir / "SNOW", src)
    stray = src / "Imu_07.csv"  # a capital letter: no pattern of husky-borealtc matches it
    shutil.copy(src / "imu_00.csv", stray)
    store = tmp_path / "store"
    assert ingest_cli(str(src), "--profile", "husky-borealtc", "--store", str(store)) == 0
    captured = capsys.readouterr()
    assert (
        f"warning: {stray}: file name matches none of the profile's patterns; skipped"
        in captured.err
    )
    assert "1 ingested, 0 unchanged, 0 failed" in captured.out
