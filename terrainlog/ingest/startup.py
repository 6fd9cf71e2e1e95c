"""What an ingest process does not need: pandas, and a collector walking its imports.

pyarrow imports pandas (about 0.2 s, a fifth of a BorealTC ingest from the command line) the
first time it converts anything (`pa.array`, `Table.from_pylist`), only to ask whether the
object is a pandas one; ingest never hands it one. `settle_without_pandas` makes pyarrow ask
once while pandas cannot be imported, so that pyarrow settles on "no pandas" for the
questions it asks in passing, and leaves an import hook behind: whenever anything imports
pandas later in the process (the CSV reader's slow path, a test, a notebook), pyarrow is told
right after the import, so pandas objects given to pyarrow convert as they always do.
Anything that asks pyarrow for pandas outright (`to_pandas`) imports it as usual. The
command line calls it for `ingest` only, before any conversion.

`fewer_collections` freezes what exists when the ingest starts (the imports: a few hundred
thousand objects that every full collection would walk again; 0.05-0.1 s of an ingest's CPU
went to the collector) and collects the youngest generation less often, for the ingest's
duration; both are undone after it. `no_collection_at_exit` spares the interpreter's exit
the same walk (the CLI's `ingest` calls both).
"""

from __future__ import annotations

import atexit
import gc
import importlib.util
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import Any

__all__ = ["fewer_collections", "no_collection_at_exit", "settle_without_pandas"]

YOUNG_THRESHOLD = 10_000  # allocations between collections of the youngest generation (700)


class _PandasGate:
    """A finder in front of every import, for pandas alone: while `hiding` (for the thread
    that hides it) pandas is not found, which pyarrow takes for pandas not installed; then
    the next import of pandas loads it as ever and tells pyarrow; after that it does nothing.
    It stays in `sys.meta_path` (removing it could make an import running beside it in
    another thread skip a finder)."""

    def __init__(self) -> None:
        self.hiding: int | None = None  # the thread pandas is hidden from
        self.told = False

    def find_spec(
        self, name: str, path: object = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if name != "pandas" or self.told:
            return None
        if self.hiding == threading.get_ident():
            raise ModuleNotFoundError("No module named 'pandas' (hidden from pyarrow)")
        if self.hiding is not None:
            return None  # another thread, meanwhile: as ever (pyarrow learns at its next ask)
        self.told = True  # the search below goes on without this finder
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenTell(spec.loader)  # type: ignore[assignment]
        return spec


class _ThenTell:
    """pandas' own loader, then pyarrow told that pandas is there."""

    def __init__(self, loader: Any) -> None:
        self._loader = loader

    def __getattr__(self, name: str) -> Any:
        return getattr(self._loader, name)

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        module: ModuleType | None = self._loader.create_module(spec)
        return module

    def exec_module(self, module: ModuleType) -> None:
        if module.__spec__ is not None:
            module.__spec__.loader = self._loader
        module.__loader__ = self._loader
        self._loader.exec_module(module)
        import pyarrow as pa

        pa.lib._pandas_api.pd  # noqa: B018 - the shim's getter imports pandas and records it


def settle_without_pandas() -> bool:
    """Have pyarrow settle on "no pandas" before its first conversion, until pandas is
    imported; False (and nothing done) where pandas is imported already or this ran."""
    if "pandas" in sys.modules or any(isinstance(f, _PandasGate) for f in sys.meta_path):
        return False
    import numpy as np
    import pyarrow as pa

    gate = _PandasGate()
    gate.hiding = threading.get_ident()
    sys.meta_path.insert(0, gate)
    try:
        pa.array(np.empty(0))  # pyarrow's first question: is this a pandas object?
    finally:
        gate.hiding = None
    if "pandas" in sys.modules:  # another thread imported it meanwhile: tell pyarrow now
        gate.told = True
        pa.lib._pandas_api.pd  # noqa: B018
        return False
    return True


def no_collection_at_exit() -> None:
    """Freeze every object when the interpreter exits (before its last collection walks
    them all: 0.04 s of a CLI ingest's exit); registered once per process."""
    if not _AT_EXIT:
        _AT_EXIT.append(True)
        atexit.register(gc.freeze)


_AT_EXIT: list[bool] = []


@contextmanager
def fewer_collections() -> Iterator[None]:
    """Within: the objects that exist now left out of collections, and the youngest
    generation collected every YOUNG_THRESHOLD allocations; as before afterwards."""
    before = gc.get_threshold()
    mine = gc.get_freeze_count() == 0  # never unfreeze what someone else froze
    if mine:
        gc.freeze()
    gc.set_threshold(max(before[0], YOUNG_THRESHOLD), *before[1:])
    try:
        yield
    finally:
        gc.set_threshold(*before)
        if mine:
            gc.unfreeze()
