"""The exceptions terrainlog raises. Every message names the file and the problem."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ModelInputError",
    "ProfileError",
    "SimulationError",
    "SourceError",
    "StoreError",
    "TerrainlogError",
]


class TerrainlogError(Exception):
    """Base class of every error terrainlog raises on purpose."""


FILE_FIELD = "(file)"  # a ProfileError's field when the problem is the file itself


class ProfileError(TerrainlogError):
    """A robot profile is malformed: names the file, the field and what was expected."""

    def __init__(self, path: str | Path, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = "" if field == FILE_FIELD else f"{field}: "  # the file is named already
        super().__init__(f"{self.path}: {where}{problem}")


class SourceError(TerrainlogError):
    """A source log cannot be ingested: names the file and the problem."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class StoreError(TerrainlogError):
    """The store is missing, locked, or inconsistent."""


class SimulationError(TerrainlogError, ValueError):
    """A simulation cannot run as asked: a bad argument or an output that exists."""


class ModelInputError(TerrainlogError, ValueError):
    """Input a model cannot take as its parameters stand (for example states too wide to
    fit in memory); the message says what to change."""
