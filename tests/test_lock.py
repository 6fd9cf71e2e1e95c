"""The committed lock (requirements/dev.txt) pins every package the dev install needs."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "dev.txt"


def _name(requirement: str) -> str:
    """The normalised project name of a requirement string ("ray[default]>=2" -> "ray")."""
    match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement.strip())
    assert match is not None, requirement
    return re.sub(r"[-_.]+", "-", match.group(0)).lower()


def _locked() -> dict[str, str]:
    pins: dict[str, str] = {}
    for line in LOCK.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        assert sep and version and " " not in line, f"not a pin: {line!r}"
        pins[_name(name)] = version
    return pins


def test_every_runtime_and_dev_requirement_is_pinned_exactly_once() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    pins = _locked()
    missing = sorted({_name(r) for r in wanted} - set(pins))
    assert not missing, f"not in {LOCK.name}: {missing} (run `make lock`)"
    for tool in ("mypy", "ruff", "pytest", "pandas-stubs", "types-pyyaml", "pip"):
        assert tool in pins, tool


def test_the_lock_agrees_with_the_exact_pins_of_pyproject() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    exact = {
        _name(r): r.split("==", 1)[1].split(";")[0].strip()
        for r in [*project["dependencies"], *project["optional-dependencies"]["dev"]]
        if "==" in r
    }
    pins = _locked()
    assert exact, "pyproject pins torch, viser, aeon exactly"
    for name, version in exact.items():
        assert pins[name] == version, (name, pins[name], version)
    # torch stays free of a local label, so the lock resolves off this machine too.
    assert "+" not in pins["torch"]


def test_make_installs_with_the_lock() -> None:
    makefile = (ROOT / "Makefile").read_text()
    installs = [line for line in makefile.splitlines() if "pip install" in line and "-e" in line]
    assert installs and all("-c $(LOCK)" in line for line in installs if "lock-venv" not in line)
