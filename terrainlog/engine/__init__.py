"""Where terrainlog's independent tasks run: this machine's processes (the default) or Ray.

`make_engine("local" | "ray", address)` builds one; `add_engine_args` gives a command
`--engine` and `--address`. Ray is imported only when a Ray engine is made, so terrainlog
runs without it (`pip install 'terrainlog[ray]'` adds it).
"""

from terrainlog.engine.base import (
    Engine,
    EngineError,
    current_engine,
    describe_engine,
    map_ordered,
    using,
)
from terrainlog.engine.cli import ENGINES, add_engine_args, engine_from_args, make_engine
from terrainlog.engine.local import LocalEngine

__all__ = [
    "ENGINES",
    "Engine",
    "EngineError",
    "LocalEngine",
    "add_engine_args",
    "current_engine",
    "describe_engine",
    "engine_from_args",
    "make_engine",
    "map_ordered",
    "using",
]
