"""docker/Dockerfile: hadolint finds nothing in it (and does find faults in a bad one), it
installs the project's own torch pin from the CPU index with the runtime extras, runs as a
non-root user with the store as a volume, bakes in no secret, and its ignore file lets in
exactly what it copies."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from docker_helpers import DOCKERFILE, REPO, ignored, stages

HADOLINT = shutil.which("hadolint") or (
    str(Path(sys.executable).with_name("hadolint"))
    if Path(sys.executable).with_name("hadolint").is_file()
    else None
)
needs_hadolint = pytest.mark.skipif(HADOLINT is None, reason="hadolint is not installed")
GIT_FILES = ["git", "ls-files", "--cached", "--others", "--exclude-standard"]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def _hadolint(path: Path) -> list[dict[str, object]]:
    assert HADOLINT is not None
    done = subprocess.run(
        [HADOLINT, "--no-color", "--format", "json", "--failure-threshold", "style", str(path)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    findings: list[dict[str, object]] = json.loads(done.stdout or "[]")
    assert (done.returncode == 0) == (findings == []), done.stderr
    return findings


@needs_hadolint
def test_hadolint_finds_nothing_in_the_dockerfile() -> None:
    assert _hadolint(DOCKERFILE) == []


@needs_hadolint
def test_hadolint_finds_the_faults_of_a_bad_dockerfile(tmp_path: Path) -> None:
    bad = tmp_path / "Dockerfile"
    bad.write_text("FROM python:latest\nRUN pip install terrainlog\nUSER root\n")
    codes = {finding["code"] for finding in _hadolint(bad)}
    assert {"DL3007", "DL3013", "DL3042", "DL3002"} <= codes


def test_the_default_target_is_the_runtime_and_runs_as_non_root() -> None:
    by_stage = stages()
    assert list(by_stage) == ["build", "build-ray", "base", "ray", "runtime"]
    for name in ("runtime", "ray"):
        users = [rest for word, rest in by_stage[name] if word == "USER"]
        assert users and re.fullmatch(r"[1-9]\d{3,}:[1-9]\d{3,}", users[-1]), (name, users)
        assert ("VOLUME", '["/store"]') in by_stage[name]
    base = " ".join(rest for word, rest in by_stage["base"] if word == "RUN")
    assert "useradd --system --uid 10001" in base and "chown terrainlog:terrainlog /store" in base
    assert ("ENTRYPOINT", '["terrainlog"]') in by_stage["runtime"]
    # Each target copies one environment: the runtime's without Ray, the ray target's with it.
    assert ("COPY", "--from=build /opt/terrainlog /opt/terrainlog") in by_stage["runtime"]
    assert ("COPY", "--from=build-ray /opt/terrainlog /opt/terrainlog") in by_stage["ray"]
    [ray_install] = [rest for word, rest in by_stage["build-ray"] if word == "RUN"]
    assert '".[query,s3,ray]"' in ray_install


def test_torch_is_the_projects_pin_from_the_cpu_index_and_the_extras_exist() -> None:
    runs = [rest for word, rest in stages()["build"] if word == "RUN"]
    [torch_run] = [r for r in runs if "torch==" in r]
    pins = [d for d in PYPROJECT["project"]["dependencies"] if d.startswith("torch")]
    assert pins == ["torch==2.13.0"] and "torch==2.13.0" in torch_run.split()
    assert "--index-url https://download.pytorch.org/whl/cpu" in torch_run
    [project_run] = [r for r in runs if '".[' in r]
    extras = re.search(r'"\.\[([^\]]+)\]"', project_run)
    assert extras is not None
    wanted = extras.group(1).split(",")
    assert set(wanted) <= set(PYPROJECT["project"]["optional-dependencies"])
    assert "dev" not in wanted and runs.index(torch_run) < runs.index(project_run)
    # torch is a dependency, not an extra: no extra may name it again.
    optional = PYPROJECT["project"]["optional-dependencies"]
    assert "torch" not in optional and "torch" not in wanted


def test_no_secret_is_baked_in() -> None:
    secretish = re.compile(r"(TOKEN|PASSWORD|SECRET|ACCESS_KEY|CREDENTIAL)", re.I)
    for stage, instructions in stages().items():
        for word, rest in instructions:
            if word in ("ENV", "ARG", "LABEL"):
                assert not secretish.search(rest), (stage, word, rest)


def _copy_sources() -> list[str]:
    sources = []
    for instructions in stages().values():
        for word, rest in instructions:
            if word == "COPY" and "--from=" not in rest:
                words = [w for w in rest.split() if not w.startswith("--")]
                sources += words[:-1]
    return sources


def test_the_ignore_file_admits_what_the_dockerfile_copies_and_nothing_private() -> None:
    sources = _copy_sources()
    assert {"pyproject.toml", "README.md", "schemas", "terrainlog"} <= set(sources)
    for source in sources:
        tracked = subprocess.run(
            [*GIT_FILES, source],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        assert tracked, source
        assert not any(ignored(path) for path in tracked), source
    for private in (
        ".env",
        "docker/.env",
        "docker/minio.env",
        ".venv/bin/python",
        ".git/config",
        "terrainlog-store/objects/x",
        "data/sample/borealtc/ICE/LICENSE",
        "tests/conftest.py",
        "terrainlog/__pycache__/cli.cpython-311.pyc",
    ):
        assert ignored(private), private
