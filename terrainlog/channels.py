"""Canonical channels and the schemas that describe them (the Python side of `schemas/`)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "SAMPLE_BLOCK_TYPE",
    "SEGMENT_TYPE",
    "Channel",
    "canonical_channels",
    "channel",
    "schema_dir",
    "schema_text",
]

SAMPLE_BLOCK_TYPE = "terrainlog_msgs/msg/SampleBlock"
SEGMENT_TYPE = "terrainlog_msgs/msg/Segment"


def schema_dir() -> Path:
    """The `schemas/` folder: inside an installed wheel, or at the top of a source tree."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_schemas", here.parent / "schemas"):
        if (candidate / "channels.yaml").is_file():
            return candidate
    raise FileNotFoundError("terrainlog's schemas/ folder is missing from the installation")


def schema_text(msgtype: str) -> str:
    """The ros2msg definition of a terrainlog message type, e.g. terrainlog_msgs/msg/SampleBlock."""
    return (schema_dir() / f"{msgtype}.msg").read_text()


@dataclass(frozen=True)
class Channel:
    """One canonical channel: its field patterns and their SI units."""

    name: str
    description: str
    fields: dict[str, str]
    categorical: bool = False

    def unit_of(self, field: str) -> str | None:
        """SI unit of a concrete field name, or None if the field does not belong here."""
        if field in self.fields:
            return self.fields[field]
        for pattern, unit in self.fields.items():
            if "{" in pattern and _pattern_regex(pattern).fullmatch(field):
                return unit
        return None

    @property
    def instanced(self) -> bool:
        """True when fields carry an instance name (a wheel, a leg, a joint)."""
        return any("{name}" in f for f in self.fields)


@cache
def _pattern_regex(pattern: str) -> re.Pattern[str]:
    regex = re.escape(pattern).replace(re.escape("{name}"), r"[A-Za-z0-9_\-]+")
    return re.compile(regex.replace(re.escape("{i}"), r"[0-9]+"))


@cache
def canonical_channels() -> dict[str, Channel]:
    """All canonical channels, read from `schemas/channels.yaml`."""
    raw: dict[str, Any] = yaml.safe_load((schema_dir() / "channels.yaml").read_text())
    return {
        name: Channel(
            name=name,
            description=str(spec.get("description", "")),
            fields={str(k): str(v) for k, v in spec["fields"].items()},
            categorical=bool(spec.get("categorical", False)),
        )
        for name, spec in raw["channels"].items()
    }


def channel(name: str) -> Channel:
    """A canonical channel by name; KeyError lists the known ones."""
    channels = canonical_channels()
    if name not in channels:
        raise KeyError(f"unknown channel {name!r}; canonical channels: {', '.join(channels)}")
    return channels[name]
