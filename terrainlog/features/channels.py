"""Finding signals by name among the rows of X ("channel/field", as in schemas/channels.yaml).

Feature extractors are given the names of X's rows (`channel_names`) and look up what they
need: a wheel's force, a joint's current, a foot's taxels. `ChannelSet` answers those
questions; `MissingChannelsError` names what a pipeline looked for and did not find.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

from terrainlog.errors import TerrainlogError

__all__ = ["ChannelSet", "MissingChannelsError", "check_channel_names", "drive_joint_hint"]

_TAXEL = re.compile(r"(?P<foot>[A-Za-z0-9_\-]+)\.normal_(?P<i>[0-9]+)")


class MissingChannelsError(TerrainlogError, ValueError):
    """The rows of X lack the channel fields a pipeline needs; names what is missing."""

    def __init__(
        self, who: str, missing: Sequence[str], have: Sequence[str], hint: str = ""
    ) -> None:
        self.who = who
        self.missing = tuple(missing)
        self.have = tuple(have)
        shown = ", ".join(self.have[:12]) + (", ..." if len(self.have) > 12 else "")
        super().__init__(
            f"{who} needs channel fields the data lacks: {', '.join(self.missing)} "
            f"(X has {len(self.have)} rows: {shown or 'none'})" + (f"; {hint}" if hint else "")
        )


def drive_joint_hint(channel_names: Sequence[str], feet: Iterable[str]) -> str:
    """Where each foot's joints are named joints/<foot><suffix> (a leg of several joints),
    what to give `drive_joint`: the suffixes every foot has a velocity or current for."""
    fields = {n.removeprefix("joints/") for n in channel_names if n.startswith("joints/")}
    common: set[str] | None = None
    for foot in feet:
        mine = {
            f[len(foot) : f.rindex(".")]
            for f in fields
            if f.startswith(foot) and f.endswith((".velocity", ".current")) and "." in f
        }
        mine.discard("")
        common = mine if common is None else common & mine
    if not common:
        return ""
    options = ", ".join(sorted(common))
    return f"its joints are joints/<foot><suffix>: give --param drive_joint=SUFFIX ({options})"


def check_channel_names(channel_names: object) -> tuple[str, ...]:
    """`channel_names` as a tuple of "channel/field" strings, or a ValueError saying why not."""
    if isinstance(channel_names, str) or not isinstance(channel_names, Iterable):
        raise ValueError(
            f"channel_names must be a sequence of 'channel/field' strings, got {channel_names!r}"
        )
    names = tuple(channel_names)
    if not names:
        raise ValueError("channel_names is empty: X needs at least one channel row")
    bad = [n for n in names if not isinstance(n, str) or "/" not in n]
    if bad:
        raise ValueError(f"channel_names must look like 'channel/field', got {bad[0]!r}")
    if len(set(names)) != len(names):
        dupe = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"channel_names repeats {dupe!r}")
    return names


@dataclass(frozen=True)
class ChannelSet:
    """The rows of X by name, with look-ups by channel, instance and field."""

    names: tuple[str, ...]
    _rows: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_rows", {n: i for i, n in enumerate(self.names)})

    def row(self, name: str) -> int | None:
        """The row of "channel/field", or None."""
        return self._rows.get(name)

    def first(self, *names: str) -> int | None:
        """The row of the first of `names` that X has, or None."""
        for name in names:
            row = self._rows.get(name)
            if row is not None:
                return row
        return None

    def instances(self, channel: str, suffixes: Iterable[str]) -> list[str]:
        """Instance names of `channel` that have a field "<instance><suffix>" for a suffix."""
        found: list[str] = []
        ends = tuple(suffixes)
        for name in self.names:
            head, _sep, fld = name.partition("/")
            if head != channel:
                continue
            for end in ends:
                if fld.endswith(end) and len(fld) > len(end):
                    instance = fld[: -len(end)]
                    if instance not in found:
                        found.append(instance)
        return found

    @cached_property
    def feet(self) -> dict[str, list[int]]:
        """Normal taxel rows of each foot (`taxels/<foot>.normal_<i>`), ordered by i."""
        by_foot: dict[str, list[tuple[int, int]]] = {}
        for row, name in enumerate(self.names):
            head, _sep, fld = name.partition("/")
            match = _TAXEL.fullmatch(fld) if head == "taxels" else None
            if match:
                by_foot.setdefault(match["foot"], []).append((int(match["i"]), row))
        return {foot: [r for _i, r in sorted(pairs)] for foot, pairs in by_foot.items()}
