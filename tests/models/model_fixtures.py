"""Fixtures of the model tests: the synthetic segments, and each pipeline fitted once."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from segment_data import build, make_segments


@pytest.fixture(scope="session")
def train_test() -> tuple[Any, ...]:
    x, y, groups = make_segments(per_class=40, seed=0)
    x_test, y_test, _g = make_segments(per_class=20, seed=7)
    return x, y, groups, x_test, y_test


@pytest.fixture(scope="session")
def fitted(train_test: tuple[Any, ...]) -> Callable[[str], Any]:
    """fitted(name): pipeline `name` fitted on the training segments (once per session)."""
    x, y, groups, _xt, _yt = train_test
    cache: dict[str, Any] = {}

    def get(name: str) -> Any:
        if name not in cache:
            cache[name] = build(name).fit(x, y, groups=groups)
        return cache[name]

    return get
