"""The engine interface: where independent tasks run (this machine's processes, or Ray).

An engine maps a function over items and yields `(position, result)` pairs as the tasks
finish, in whatever order they finish; callers that need an order put the results back
by position. Arguments every task shares (`shared`) are sent once where the engine can
(Ray's object store), not once per task.
"""

from __future__ import annotations

import contextlib
import contextvars
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from terrainlog.errors import TerrainlogError

__all__ = ["Engine", "EngineError", "current_engine", "describe_engine", "map_ordered", "using"]

T = TypeVar("T")
R = TypeVar("R")


class EngineError(TerrainlogError):
    """An engine that cannot start (Ray missing, no cluster at the address) or a task that
    failed for good (its worker died more often than the retries allow)."""


class Engine(ABC):
    """Runs independent tasks; `name` is what records and reports call it. `shares_files`:
    whether the tasks see this process's files (a folder it made), so a task may write
    where the caller says instead of sending its output back."""

    name: str = "engine"
    shares_files: bool = True

    @abstractmethod
    def map(
        self, fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...] = ()
    ) -> Iterator[tuple[int, R]]:
        """`fn(item, *shared)` for every item; yields (position of the item, result) as each
        task finishes. A task's exception is raised here (after which no more are yielded)."""

    def trials(self, objective: Callable[[T], float], candidates: Sequence[T]) -> list[float]:
        """The objective's value of every candidate of a search, in the candidates' order:
        independent trials (a generation of CMA-ES, a grid)."""
        return [float(v) for v in map_ordered(self, objective, candidates)]

    def describe(self) -> dict[str, Any]:
        """What a run's record says of the engine: its `name`, `address` (the cluster's, or
        "local" for this machine) and `workers` (the tasks it can run at once)."""
        return {"name": self.name, "address": "local", "workers": 1}

    def close(self) -> None:
        """Give back what the engine started (processes, a local Ray instance)."""
        return None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def describe_engine(record: dict[str, Any] | None) -> str:
    """An engine record (`Engine.describe`) in words: "ray at HOST:PORT, 16 workers",
    "ray (local instance), 2 workers", "local, 1 worker"; "-" for none (runs recorded
    before engines were)."""
    if not record:
        return "-"
    name = str(record.get("name", "?"))
    workers = int(record.get("workers") or 0)
    address = str(record.get("address") or "local")
    if address != "local":
        name += f" at {address}"
    elif name != "local":
        name += " (local instance)"
    return f"{name}, {workers} worker{'' if workers == 1 else 's'}"


def map_ordered(
    engine: Engine, fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...] = ()
) -> list[R]:
    """`engine.map`'s results in the items' order."""
    results: dict[int, R] = dict(engine.map(fn, items, shared))
    return [results[i] for i in range(len(items))]


_CURRENT: contextvars.ContextVar[Engine | None] = contextvars.ContextVar(
    "terrainlog_engine", default=None
)


def current_engine() -> Engine | None:
    """The engine work nested in a job should use (a search inside a fit), if one is set."""
    return _CURRENT.get()


@contextlib.contextmanager
def using(engine: Engine | None) -> Iterator[None]:
    """Make `engine` the current engine inside the block (None: none)."""
    token = _CURRENT.set(engine)
    try:
        yield
    finally:
        _CURRENT.reset(token)
