"""The test session's one Ray instance (a pytest plugin named in tests/conftest.py).

Every test that runs on Ray takes `ray_engine`: a local instance of two CPUs, started the
first time a test asks for it and shut down at the end of the session, so a session pays
Ray's start (seconds on a quiet machine, a minute or more at load 10-20) once. It starts
through `RayEngine`, so with terrainlog's start wait ($TERRAINLOG_RAY_START_WAIT_S, default
300 s; docs/scaling.md), not Ray's own 30 s. Every RayEngine made while it runs, and the
CLI's `--engine ray`, joins it. Ray is imported only when a test asks: a session without Ray
tests never pays for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture(scope="session")
def ray_engine() -> Iterator[Any]:
    pytest.importorskip("ray")
    from terrainlog.engine.ray_engine import RayEngine

    engine = RayEngine(num_cpus=2)
    yield engine
    engine.close()
