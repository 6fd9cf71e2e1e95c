"""The `terrainlog` command: one module per command group, one place that handles errors.

Each module in `COMMAND_MODULES` registers its parsers (`register(commands)`) and attaches a
handler to each; `main` parses, runs the handler and turns a `TerrainlogError` into
`terrainlog: error: ...` with exit code 1. Any other failure of a running command (a full
disk, a crash in a library) is one line too, `terrainlog: error: unexpected TYPE: ...`,
exit 1 (TERRAINLOG_DEBUG=1 shows its traceback instead). A closed output pipe
(`terrainlog logs | head`) ends the command quietly.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

from terrainlog.cli import (
    ablation,
    dataset,
    export,
    ingest,
    jobs,
    label,
    labels,
    logs,
    models,
    profile,
    retrain,
    segment,
    simulate,
    store,
)
from terrainlog.errors import TerrainlogError

__all__ = ["COMMAND_MODULES", "build_parser", "main"]

# In the order `terrainlog --help` lists them: the data flow, then the tools.
COMMAND_MODULES: tuple[ModuleType, ...] = (
    ingest,
    logs,
    segment,
    labels,
    label,
    dataset,
    jobs,
    ablation,
    retrain,
    models,
    store,
    profile,
    simulate,
    export,
)

EXIT_BROKEN_PIPE = 141  # what a shell reports for a process ended by SIGPIPE


class _Version(argparse.Action):
    """--version, the package's metadata read only when asked for."""

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        import terrainlog

        print(f"terrainlog {terrainlog.__version__}")  # on stdout, as argparse's own
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="terrainlog",
        description="Robot proprioceptive logs into a versioned store for terrain learning.",
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="print the version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _run(argv)
    except BrokenPipeError:
        # The reader went away (`| head`): send what is left of our output nowhere, quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.handler(args)
        sys.stdout.flush()
    except TerrainlogError as exc:
        print(f"terrainlog: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("terrainlog: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        raise
    except Exception as exc:
        if os.environ.get("TERRAINLOG_DEBUG"):
            raise
        first = (str(exc).strip().splitlines() or [""])[0]
        print(
            f"terrainlog: error: unexpected {type(exc).__name__}: {first} "
            "(TERRAINLOG_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return 1
    return code
