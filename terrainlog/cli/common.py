"""What every command module shares: registering a command, common options, tables.

A command module has one `register(commands)` function. It adds its parsers with
`add_command(commands, handler)`: the handler's docstring is the command's help, and the
parser records the handler, so `terrainlog.cli.main` dispatches without knowing any command
by name. Handlers return an exit code and raise
`TerrainlogError` for anything a user can fix; `main` prints those as one line.

Only argparse and the standard library are imported here: the work behind a command is
imported inside its handler, so `terrainlog --help` starts fast.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from terrainlog.errors import TerrainlogError
from terrainlog.text import format_rows

__all__ = [
    "Handler",
    "Subcommands",
    "add_command",
    "add_group",
    "author_name",
    "find_log",
    "format_rows",
    "json_text",
    "json_value",
    "key_values",
    "log_ids_arg",
    "open_store",
    "param_arg",
    "plural",
    "print_json",
    "print_json_lines",
    "print_rows",
    "segment_text",
    "store_arg",
    "store_location_arg",
]

Handler = Callable[[argparse.Namespace], int]
Subcommands = Any  # argparse's private _SubParsersAction


def add_command(
    commands: Subcommands,
    handler: Handler,
    *,
    name: str | None = None,
    epilog: str | None = None,
    store: bool = False,
    json: str | None = None,
) -> argparse.ArgumentParser:
    """Add a command run by `handler`, documented by the handler's own docstring.

    The name is the handler's without its leading underscore unless given; the docstring's
    first line is the one-line help, the rest the description. `store` adds --store, `json`
    adds --json with that help text. An epilog keeps its line breaks.
    """
    summary, _, details = (handler.__doc__ or "").strip().partition("\n")
    parser: argparse.ArgumentParser = commands.add_parser(
        name or handler.__name__.lstrip("_"),
        help=summary,
        description=" ".join(details.split()) or summary,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter if epilog else argparse.HelpFormatter,
    )
    parser.set_defaults(handler=handler)
    if store:
        store_arg(parser)
    if json:
        parser.add_argument("--json", action="store_true", help=json)
    return parser


def add_group(commands: Subcommands, name: str, doc: str) -> Subcommands:
    """A command group such as `labels` or `store`: its actions are added to what it returns.

    `doc` is the group's help line, a blank line, then its description."""
    summary, _, details = doc.strip().partition("\n")
    group = commands.add_parser(
        name, help=summary, description=" ".join(details.split()) or summary
    )
    return group.add_subparsers(dest=f"{name}_command", required=True, metavar="ACTION")


def store_arg(parser: argparse.ArgumentParser) -> None:
    """`--store DIR|s3://BUCKET/PREFIX`, defaulting to $TERRAINLOG_STORE or ./terrainlog-store."""
    parser.add_argument(
        "--store",
        type=store_location_arg,
        default=store_location_arg(os.environ.get("TERRAINLOG_STORE", "terrainlog-store")),
        metavar="STORE",
        help="store folder or s3://bucket/prefix (S3 or S3-compatible: endpoint, region and "
        "credentials from the AWS_* variables; default: $TERRAINLOG_STORE or ./terrainlog-store)",
    )


def store_location_arg(text: str) -> Any:
    """A `--store` value: a folder's Path, or an S3 location for an URI (the store package
    is imported for URIs only, so that `--help` stays fast). A malformed URI stays a string:
    opening it raises the error that names it (exit 1)."""
    if "://" not in text and not text.lower().startswith("s3:"):
        return Path(text)
    from terrainlog.store.files import store_location

    try:
        return store_location(text)
    except TerrainlogError:
        return text


def param_arg(parser: argparse.ArgumentParser, help: str) -> None:
    """`--param KEY=VALUE`, repeatable; read them with `key_values(args.param)`."""
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help=help)


def open_store(args: argparse.Namespace) -> Any:
    """The store named by `--store`, which must exist."""
    from terrainlog.store import Store

    return Store.open(args.store)


def find_log(store: Any, ref: str) -> dict[str, Any]:
    """The one log whose name is `ref`, else whose id starts with `ref`: how every command
    that takes a LOG resolves it (`log_ids_arg` for several)."""
    rows = store.logs_table().to_pylist()
    hits = [r for r in rows if r["name"] == ref] or [r for r in rows if r["log_id"].startswith(ref)]
    if len(hits) != 1:
        some = ", ".join(sorted(r["name"] for r in rows)[:5]) or "none"
        raise TerrainlogError(
            f"{store.root}: {len(hits)} logs have the id prefix or name {ref!r} "
            f"(names: {some}{', …' if len(rows) > 5 else ''}; see `terrainlog logs`)"
        )
    found: dict[str, Any] = hits[0]
    return found


def log_ids_arg(store: Any, refs: Iterable[str]) -> list[str]:
    """The full log ids of LOG arguments (log names or id prefixes, as `find_log` takes
    them); each must name exactly one log."""
    return [str(find_log(store, ref)["log_id"]) for ref in refs]


def key_values(items: Iterable[str], option: str = "--param") -> dict[str, str]:
    """`KEY=VALUE` arguments as a dict of strings; a malformed one names the option."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise TerrainlogError(f"{option} {item!r}: expected KEY=VALUE")
        out[key.strip()] = value
    return out


def author_name(given: str | None) -> str:
    """Who labels: the given name, else $TERRAINLOG_AUTHOR, else the login name."""
    import getpass

    if given:
        return given
    try:
        return os.environ.get("TERRAINLOG_AUTHOR") or getpass.getuser()
    except (KeyError, OSError) as exc:
        raise TerrainlogError("no login name to use as author; give --author") from exc


def print_rows(rows: Sequence[Sequence[str]], *, right: bool = False) -> None:
    for line in format_rows(rows, right=right):
        print(line)


def segment_text(row: Mapping[str, Any]) -> str:
    """The columns every segment listing starts with: id, log, kind and member."""
    return f"{row['segment_id']:16}  {row['log_id']:16}  {row['kind']:7} {row['member'] or '-':8}"


def json_value(value: Any) -> Any:
    """What JSON cannot hold as it is, as every `--json` output writes it: a timestamp (a
    datetime, a date, a pandas Timestamp: anything with `isoformat`) as ISO 8601 text with
    its "T", a path or any other object as its text."""
    isoformat = getattr(value, "isoformat", None)
    if callable(isoformat):
        return str(isoformat())
    return str(value)


def json_text(document: Any, *, indent: int | None = None) -> str:
    """`document` as the JSON text of every `--json` output (see `json_value`)."""
    return json.dumps(document, default=json_value, indent=indent)


def print_json(document: Any, *, indent: int | None = None) -> None:
    """One JSON document (the result of a command; timestamps in ISO 8601)."""
    print(json_text(document, indent=indent))


def print_json_lines(rows: Iterable[Any]) -> None:
    """One JSON object per line, for listings (timestamps in ISO 8601)."""
    for row in rows:
        print(json_text(row))


def plural(count: int, noun: str, many: str | None = None) -> str:
    """`1 run`, `2 runs` (`many`: the plural where it is not noun + "s")."""
    return f"{count} {noun if count == 1 else (many or noun + 's')}"
