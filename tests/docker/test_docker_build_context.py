"""What the image's build gets: the repository's files that docker/Dockerfile.dockerignore
admits build a terrainlog wheel (as the Dockerfile's `pip install ".[query,s3]"` does),
and the package from that wheel runs, schemas included. Slow: pip fetches the build backend
(hatchling) from the package index."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from docker_helpers import REPO, ignored

pytestmark = pytest.mark.slow


def _context(into: Path) -> list[str]:
    """Copy the build context docker would send into `into`; its top-level entries."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    admitted = [f for f in listed if not ignored(f) and (REPO / f).is_file()]
    for name in admitted:
        (into / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, into / name)
    return sorted({name.split("/")[0] for name in admitted})


def test_the_build_context_builds_a_wheel_that_runs(tmp_path: Path) -> None:
    context, wheels, unpacked = tmp_path / "context", tmp_path / "wheels", tmp_path / "site"
    tops = _context(context)
    assert tops == ["README.md", "docker", "pyproject.toml", "schemas", "terrainlog"]
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), "."],
        cwd=context,
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    if built.returncode != 0 and "hatchling" in built.stderr and "No matching" in built.stderr:
        pytest.skip("the build backend (hatchling) cannot be fetched here")
    assert built.returncode == 0, built.stderr
    [wheel] = wheels.glob("terrainlog-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        archive.extractall(unpacked)
    assert "terrainlog/_schemas/channels.yaml" in names
    env = os.environ | {"PYTHONPATH": str(unpacked)}
    ran = subprocess.run(
        [
            sys.executable,
            "-c",
            "import terrainlog, terrainlog.channels as c, terrainlog.cli as cli; "
            "print(terrainlog.__file__); print(c.schema_dir()); "
            "print(len(c.canonical_channels())); "
            "cli.build_parser().parse_args(['label', '--help'])",
        ],
        env=env,
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
        cwd=tmp_path,
    )
    lines = ran.stdout.splitlines()
    assert lines[0] == str(unpacked / "terrainlog" / "__init__.py"), ran.stdout + ran.stderr
    assert lines[1] == str(unpacked / "terrainlog" / "_schemas"), ran.stdout
    assert int(lines[2]) > 0 and "--allow-host" in ran.stdout, ran.stdout + ran.stderr
