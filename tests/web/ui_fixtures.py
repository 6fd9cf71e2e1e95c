"""Fixtures the browser tests of the labelling UI share, one of each per module: a pytest
plugin that a module takes with `pytest_plugins = ["ui_fixtures"]` (not a conftest.py: a
second conftest module would shadow tests/conftest.py for every `from conftest import`).


- `chromium`: Debian's chromium, launched once per module;
- `store`: a store made from a simulated hexapod log (`ui_support.simulated_store`);
- `server`: `terrainlog label` on that store, for the module's `SEGMENTS` kind (default:
  patch).

A module overrides any of them by defining a fixture of the same name. The marks a browser
test module sets are `ui_support.BROWSER_TEST`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from harness import LabelServer, browser
from ui_support import simulated_store


@pytest.fixture(scope="module")
def chromium() -> Iterator[Any]:
    with browser() as launched:
        yield launched


@pytest.fixture(scope="module")
def store(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_store(tmp_path_factory, request.module.__name__.rsplit(".", 1)[-1])


@pytest.fixture(scope="module")
def server(request: pytest.FixtureRequest, store: Path) -> Iterator[LabelServer]:
    kind = getattr(request.module, "SEGMENTS", "patch")
    with LabelServer(store, "--segments", kind) as running:
        yield running
