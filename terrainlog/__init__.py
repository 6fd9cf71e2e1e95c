"""terrainlog: proprioceptive robot logs into a versioned store for terrain classification."""

from typing import Any

__all__ = ["__version__"]


def __getattr__(name: str) -> Any:
    """`__version__`, read from the installed package's metadata when first asked for
    (importlib.metadata costs about 40 ms, a tenth of a small ingest's start)."""
    if name != "__version__":
        raise AttributeError(f"module 'terrainlog' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("terrainlog")
    except PackageNotFoundError:  # running from a source tree that is not installed
        found = "0.0.0+unknown"
    globals()["__version__"] = found
    return found
