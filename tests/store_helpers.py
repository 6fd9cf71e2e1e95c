"""Stores for the store and reader tests, made through the library (no CLI in the loop)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from terrainlog.ingest import discover, ingest
from terrainlog.profiles import load_profile
from terrainlog.store import Store

__all__ = ["REPO", "ingest_into", "run_cli"]

REPO = Path(__file__).resolve().parents[1]


def ingest_into(root: Path, *sources: Path, profile: str = "husky-borealtc") -> Store:
    """Ingest `sources` into the store at `root` (created if needed); every log must land."""
    loaded = load_profile(profile)
    store = Store.open(root, create=True)
    outcomes = ingest(store, discover(list(sources), loaded), loaded, jobs=1)
    failed = [o.error for o in outcomes if o.status == "failed"]
    assert not failed, failed
    return store


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """`python -m terrainlog ARGS` in a fresh process, its output captured; `env` adds to
    its environment."""
    env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "terrainlog", *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=REPO,
    )
