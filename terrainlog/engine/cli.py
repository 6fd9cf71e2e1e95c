"""`--engine {local,ray}` and `--address` for the commands that fan work out, and the factory."""

from __future__ import annotations

import argparse

from terrainlog.engine.base import Engine, EngineError
from terrainlog.engine.local import LocalEngine

__all__ = ["ENGINES", "add_engine_args", "engine_from_args", "make_engine"]

ENGINES = ("local", "ray")


def make_engine(
    name: str, address: str | None = None, *, jobs: int = 1, start_method: str = "forkserver"
) -> Engine:
    """The engine called `name`: "local" (`jobs` processes of this machine, started by
    `start_method`) or "ray" (the cluster at `address`; None starts a local Ray instance)."""
    if name == "local":
        if address is not None:
            raise EngineError("--address is for --engine ray; the local engine has none")
        return LocalEngine(jobs, start_method=start_method)
    if name == "ray":
        from terrainlog.engine.ray_engine import RayEngine

        try:
            return RayEngine(address)
        except EngineError:
            raise
        except (Exception, SystemExit) as exc:  # Ray's own start-up failures, of any type
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise EngineError(
                f"--engine ray: could not start or join {where}: {_one_line(exc)}"
            ) from exc
    raise EngineError(f"unknown engine {name!r}; expected one of: {', '.join(ENGINES)}")


def _one_line(exc: BaseException) -> str:
    """An exception as one line: its type and the first line of its message."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def add_engine_args(parser: argparse.ArgumentParser, what: str) -> None:
    """`--engine` and `--address`; `what` says what the engine runs, ending the help's
    "where ..." (e.g. "logs are read")."""
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help=f"where {what}: local (this machine's processes, the default) or ray "
        "(tasks on a Ray cluster; needs pip install 'terrainlog[ray]')",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="the Ray cluster to join (HOST:PORT of `ray start --head`, or auto); default: "
        "start a local Ray instance",
    )


def engine_from_args(
    args: argparse.Namespace, *, jobs: int = 1, start_method: str = "forkserver"
) -> Engine:
    """The engine the command's --engine and --address name."""
    return make_engine(args.engine, args.address, jobs=jobs, start_method=start_method)
