"""The shipped scheduling files: the example config loads, the timer catches up missed runs,
and every command line they hold parses as a `terrainlog retrain` command."""

from __future__ import annotations

import configparser
import shlex

from retrain_helpers import REPO

from terrainlog.cli import build_parser
from terrainlog.retrain import load_config

DEPLOY = REPO / "deploy"


def _unit(name: str) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str  # type: ignore[assignment, method-assign]
    parser.read_string((DEPLOY / name).read_text())
    return parser


def _parses(command: str) -> None:
    words = shlex.split(command)
    start = next(i for i, w in enumerate(words) if w.endswith("terrainlog"))
    args = build_parser().parse_args(
        words[start + 1 : words.index(">>")] if ">>" in words else words[start + 1 :]
    )
    assert args.command == "retrain"


def test_the_example_config_loads() -> None:
    config = load_config(DEPLOY / "retrain.yaml")
    assert config.name == "terrain" and [c.pipeline for c in config.candidates] == [
        "alof-adaboost",
        "minirocket",
    ]
    assert config.reports == DEPLOY / "reports" and config.hooks.on_failure
    # the UI's "least confident" order and the suggestions read calibrated confidences
    assert {c.calibrate for c in config.candidates} == {"isotonic"}


def test_the_timer_is_persistent_and_starts_the_service() -> None:
    timer = _unit("terrainlog-retrain.timer")
    assert timer["Timer"]["Persistent"] == "true"
    assert timer["Timer"]["Unit"] == "terrainlog-retrain.service"
    service = _unit("terrainlog-retrain.service")
    assert service["Service"]["Type"] == "oneshot"
    _parses(service["Service"]["ExecStart"])


def test_the_cron_line_is_a_retrain() -> None:
    lines = [
        line
        for line in (DEPLOY / "crontab.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    [line] = lines
    assert len(line.split()[:5]) == 5
    _parses(" ".join(line.split()[5:]).split("&&")[-1])
