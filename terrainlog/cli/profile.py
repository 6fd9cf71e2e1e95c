"""`terrainlog profile list|show|check|reference`: the robot profiles."""

from __future__ import annotations

import argparse

from terrainlog.cli.common import (
    Subcommands,
    add_command,
    add_group,
    print_json,
    print_json_lines,
)

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    actions = add_group(
        commands,
        "profile",
        """robot profiles

        List the builtin robot profiles, print one, or check a profile file. The format is
        described in docs/profiles.md.""",
    )
    check = add_command(actions, _check, json="print the result as JSON")
    check.add_argument("file", help="profile YAML file or builtin name")
    add_command(actions, _list, json="one JSON object per profile")
    show = add_command(actions, _show, json="print the profile's keys as one JSON document")
    show.add_argument("name", metavar="NAME", help="builtin profile name or YAML file")
    add_command(actions, _reference)


def _list(args: argparse.Namespace) -> int:
    """list builtin profiles

    List the robot profiles shipped with terrainlog.
    """
    from terrainlog.profiles import builtin_profiles, load_profile

    profiles = [(name, load_profile(name)) for name in builtin_profiles()]
    if args.json:
        print_json_lines(
            {"name": name, "format": p.format, "robot": p.robot, "description": p.description}
            for name, p in profiles
        )
        return 0
    for name, p in profiles:
        print(f"{name}  ({p.format}, robot {p.robot}): {p.description}")
    return 0


def _show(args: argparse.Namespace) -> int:
    """print a profile

    Print a builtin profile's YAML, comments and all (each is a full example to copy from),
    or a profile file's, once it validates; with --json its keys as one JSON document.
    """
    from pathlib import Path

    import yaml

    from terrainlog.profiles import builtin_profiles, load_profile

    load_profile(args.name)  # refuses a profile that does not validate, naming every problem
    path = builtin_profiles().get(args.name, Path(args.name))
    text = path.read_text(encoding="utf-8")
    if args.json:
        print_json(yaml.safe_load(text))
    else:
        print(text, end="" if text.endswith("\n") else "\n")
    return 0


def _reference(args: argparse.Namespace) -> int:
    """print the profile format reference

    Print the reference of every profile key with its type, default and meaning (the text of
    docs/profiles.md), generated from the table the validator itself reads.
    """
    from terrainlog.profiles.keys import reference

    print(reference(), end="")
    return 0


def _check(args: argparse.Namespace) -> int:
    """validate a profile file

    Validate a robot profile; exits 1 naming every field that is wrong (with --json: a
    document with valid false and the problems, on stdout).
    """
    from terrainlog.errors import ProfileError
    from terrainlog.profiles import load_profile

    try:
        p = load_profile(args.file)
    except ProfileError as exc:
        if not args.json:
            raise
        problems = getattr(exc, "problems", None) or [exc]
        print_json(
            {
                "file": args.file,
                "valid": False,
                "problems": [{"field": q.field, "problem": q.problem} for q in problems],
            }
        )
        return 1
    if args.json:
        print_json(
            {
                "file": args.file,
                "valid": True,
                "name": p.name,
                "format": p.format,
                "robot": p.robot,
                "channels": list(p.channels),
            }
        )
        return 0
    print(
        f"{args.file}: valid profile {p.name} ({p.format}, robot {p.robot}); "
        f"channels: {', '.join(p.channels)}"
    )
    return 0
