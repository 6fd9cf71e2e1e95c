"""Every key of the profile format, declared as data.

The validator (`model.py`) reads the allowed keys, their kinds and their defaults from here, and
`reference()` writes docs/profiles.md from the same table, so the reference page cannot drift
from what `load_profile` accepts. Regenerate the page with
`python -m terrainlog.profiles > docs/profiles.md`; a test checks it is in sync.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

__all__ = [
    "DEFAULT_MAX_RATE_RATIO",
    "RATE_DEFAULTS",
    "REQUIRED",
    "SECTIONS",
    "Key",
    "Section",
    "key",
    "reference",
    "section",
]


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()  # the key has no default

# Kinds of value, each with the text the reference gives for it.
KINDS = {
    "text": "string",
    "number": "finite number",
    "positive": "finite number > 0",
    "ratio": "finite number >= 1",
    "flag": "true or false",
    "choice": "one of the listed words",
    "regex": "regular expression (RE2 syntax, matched in linear time: no backreferences "
    "or lookaround)",
    "rate": "`auto` or a finite number > 0",
    "range": "list of two finite numbers > 0, low < high",
    "names": "list of strings",
    "mapping": "mapping",
    "list": "list",
    "any": "string, number or list of those",
}

# Plausible source rates (Hz) per canonical channel, and how far the common clock may resample
# a channel before ingest refuses it. GNSS fixes are slow by nature (1-20 Hz beside an IMU at
# hundreds of Hz), so their ratio is not limited by default.
DEFAULT_MAX_RATE_RATIO = 10.0
RATE_DEFAULTS: dict[str, tuple[float, float, float]] = {
    # channel: (lowest Hz, highest Hz, max ratio to the clock)
    "imu": (1.0, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "leg_accel": (1.0, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "taxels": (1.0, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "wrench": (1.0, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "joints": (0.5, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "wheels": (0.5, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "odometry": (0.2, 50_000.0, DEFAULT_MAX_RATE_RATIO),
    "gnss": (0.01, 1_000.0, math.inf),
}


@dataclass(frozen=True)
class Key:
    """One key of a profile section."""

    name: str
    kind: str  # one of KINDS
    doc: str
    default: Any = REQUIRED
    choices: tuple[str, ...] = ()
    example: str = ""

    @property
    def type_text(self) -> str:
        if self.kind == "choice":
            return " \\| ".join(f"`{c}`" for c in self.choices)
        return KINDS[self.kind]

    @property
    def default_text(self) -> str:
        if self.default is REQUIRED:
            return "required"
        if self.default is None:
            return "none"
        if self.default == "":
            return "empty"
        if isinstance(self.default, str) and self.default.startswith("("):
            return self.default  # computed, e.g. (name): described in the meaning
        if isinstance(self.default, bool):
            return "`true`" if self.default else "`false`"
        return f"`{self.default}`"


@dataclass(frozen=True)
class Section:
    """A mapping of the profile: where it sits (a dotted path with placeholders) and its keys.

    `open` names what the keys of an open mapping are (user-chosen roles, type names), in
    which case `keys` describes the value under each of them.
    """

    path: str
    doc: str
    keys: tuple[Key, ...] = ()
    open: str = ""
    example: str = ""

    def names(self) -> set[str]:
        return {k.name for k in self.keys}

    def key(self, name: str) -> Key:
        for k in self.keys:
            if k.name == name:
                return k
        raise KeyError(f"{self.path}.{name}")


_TOP = Section(
    "(top level)",
    "The profile itself.",
    (
        Key("name", "text", "Profile name, shown in the logs table.", example="husky-borealtc"),
        Key("robot", "text", "Robot name; the profile name when omitted.", default="(name)"),
        Key("description", "text", "One line for `terrainlog profile list`.", default=""),
        Key("format", "choice", "What the sources are: CSV files or bags.", choices=("csv", "bag")),
        Key(
            "rate_hz",
            "rate",
            "Rate of the common clock; `auto` takes the fastest source channel's median rate.",
            default="auto",
            example="100",
        ),
        Key(
            "stamp",
            "choice",
            "Bags: time of a message from its header stamp (the log time where it has none) or "
            "always from the log time.",
            default="header",
            choices=("header", "log"),
        ),
        Key("constants", "mapping", "Robot constants (see constants).", default={}),
        Key("csv", "mapping", "CSV files (see csv); required with format: csv.", default=None),
        Key("channels", "mapping", "Canonical channels and their sources (see channels)."),
        Key("terrain", "mapping", "Where a log's terrain comes from (see terrain).", default={}),
        Key("timestamps", "mapping", "Timestamp policy (see timestamps).", default={}),
        Key("resample", "mapping", "Gap limits (see resample).", default={}),
        Key("checks", "mapping", "Plausibility checks (see checks).", default={}),
        Key("types", "mapping", "Message definitions bags lack (see types).", default={}),
        Key("segments", "list", "Segmentations run at ingest (see segments).", default=[]),
    ),
)

_CSV = Section(
    "csv",
    "CSV sources: which files make one run, and which named groups of their names are kept.",
    (
        Key("files", "mapping", "File roles (see csv.files.ROLE); at least one."),
        Key(
            "meta",
            "names",
            "Named groups of the file patterns (other than `run`) recorded as log metadata "
            "`meta.<group>` in the logs table. Omitted: every named group other than `run` and "
            "the terrain group is recorded. Given: a group listed nowhere (not run, not "
            "terrain.group, not here) is an error, so no part of a file name is dropped "
            "silently.",
            default=None,
            example="[user, manoeuvre]",
        ),
    ),
)

_CSV_FILE = Section(
    "csv.files.ROLE",
    "One kind of file of a run (ROLE is a name you choose, e.g. imu). Files whose names give "
    "the same `run` and the same values of every other named group, in one folder, make one "
    "log. Every pattern must have the same named groups. A pattern without a `run` group "
    "(file names without a trial number) makes every file a run of its own, named after the "
    "file's stem (`csv/grass_alice` for `csv/grass_alice.csv`); that needs a single file role.",
    (
        Key(
            "pattern",
            "regex",
            "Full match of the file name. A named group `(?P<run>...)` says which run a file "
            "belongs to; without one, the run is the file's stem. Other named groups (e.g. "
            "`(?P<user>...)`) become log metadata or the terrain.",
            example="'(?P<terrain>[a-z]+)_(?P<user>[a-z]+)_(?P<run>\\d+)\\.csv'",
        ),
        Key("required", "flag", "A run without this file fails.", default=True),
        Key("time", "mapping", "The time column (see csv.files.ROLE.time).", default={}),
    ),
)

_CSV_TIME = Section(
    "csv.files.ROLE.time",
    "The time column of a file.",
    (
        Key("column", "text", "Column name.", default="time"),
        Key(
            "unit",
            "choice",
            "Unit of the column; a wrong unit shows as a rate error at ingest.",
            default="s",
            choices=("s", "ms", "us", "ns", "iso8601"),
        ),
    ),
)

_CHANNEL = Section(
    "channels.CHANNEL",
    "One canonical channel (schemas/channels.yaml: imu, leg_accel, taxels, wrench, joints, "
    "wheels, gnss, odometry) and where it comes from.",
    (
        Key("from", "mapping", "The source (see channels.CHANNEL.from)."),
        Key("required", "flag", "A log without this channel fails.", default=False),
        Key(
            "multiple",
            "choice",
            "Bags, several topics match: take the first (and warn), one instance per topic, "
            "or refuse.",
            default="first",
            choices=("first", "instances", "error"),
        ),
        Key("fields", "mapping", "Canonical fields (see channels.CHANNEL.fields.FIELD).", {}),
        Key("by_name", "mapping", "Per-name fields (see channels.CHANNEL.by_name).", None),
        Key("enu", "flag", "gnss only: add east/north/up metres from the first fix.", False),
        Key("max_gap_s", "positive", "Gap limit of this channel (see resample).", None),
        Key(
            "instance",
            "regex",
            "With multiple: instances, names an instance from its topic by `(?P<name>...)`.",
            default=None,
            example="'/leg_(?P<name>[a-z]+)/accel'",
        ),
        Key(
            "max_rate_ratio",
            "ratio",
            "How many times the common clock may upsample or decimate this channel; beyond it "
            "the log fails (a wrong time unit shows as 1000x). Default 10, unlimited for gnss.",
            default="10",
            example="20",
        ),
        Key(
            "rate_range_hz",
            "range",
            "Plausible source rate; outside it the log fails. Defaults per channel: "
            + "; ".join(f"{c} {lo:g}-{hi:g}" for c, (lo, hi, _r) in RATE_DEFAULTS.items())
            + ".",
            default="(per channel)",
            example="[50, 2000]",
        ),
        Key(
            "drop_fields",
            "list",
            "Bags: fields to drop from a topic whose first message marks them unknown (see "
            "channels.CHANNEL.drop_fields[i]).",
            default=[],
        ),
    ),
)

_FROM = Section(
    "channels.CHANNEL.from",
    "CSV: `file`. Bags: `topic`, `type` or both (a topic matches when it matches every one given).",
    (
        Key("file", "text", "CSV: a role of csv.files.", default=None, example="imu"),
        Key("topic", "text", "Bags: an exact topic.", default=None, example="/imu/data"),
        Key("type", "text", "Bags: a message type.", default=None, example="sensor_msgs/msg/Imu"),
    ),
)

_FIELD = Section(
    "channels.CHANNEL.fields.FIELD",
    "One canonical field (FIELD, e.g. linear_acceleration.x; `{name}.force.z` with multiple: "
    "instances) and its source. The value read is `source * unit factor * scale + offset`.",
    (
        Key("column", "text", "CSV: the column.", default=None, example="ax"),
        Key("path", "text", "Bags: the message path.", default=None, example="wrench.force.x"),
        Key("unit", "text", "Unit of the source; converted to the field's SI unit.", "(SI)"),
        Key("scale", "number", "Multiplier after the unit conversion.", default=1.0),
        Key("offset", "number", "Added after scaling.", default=0.0),
    ),
)

_BY_NAME = Section(
    "channels.CHANNEL.by_name",
    "Bags: fields from parallel arrays keyed by a name array (sensor_msgs/JointState): "
    "`<name>.<suffix>` for every name the pattern matches.",
    (
        Key("names", "text", "Path of the name array.", default="name"),
        Key("fields", "mapping", "Suffixes (see channels.CHANNEL.by_name.fields.SUFFIX)."),
        Key(
            "match",
            "regex",
            "Only names it fully matches (e.g. wheel joints); every name when omitted.",
            default=None,
            example="'.*wheel.*'",
        ),
    ),
)

_BY_NAME_FIELD = Section(
    "channels.CHANNEL.by_name.fields.SUFFIX",
    "One per-name field (SUFFIX, e.g. velocity or angular_speed).",
    (
        Key("path", "text", "Path of the array.", example="velocity"),
        Key("unit", "text", "Unit of the source.", "(SI)"),
        Key("scale", "number", "Multiplier after the unit conversion.", default=1.0),
        Key("offset", "number", "Added after scaling.", default=0.0),
    ),
)

_DROP = Section(
    "channels.CHANNEL.drop_fields[i]",
    "A rule: when the first message of a topic has `when` equal to `equals`, the fields "
    "`fields` (globs) are left out of the channel for that topic (sensor_msgs/Imu marks an "
    "unknown orientation by orientation_covariance[0] = -1).",
    (
        Key("when", "text", "Message path tested.", example="orientation_covariance[0]"),
        Key("equals", "number", "The value that marks the fields unknown.", example="-1"),
        Key("fields", "names", "Canonical field globs dropped.", example="['orientation.*']"),
    ),
)

_TERRAIN = Section(
    "terrain",
    "Where a log's terrain comes from, first match wins: a per-row column, a named group of "
    "the file name, the folder name.",
    (
        Key("column", "mapping", "Per-row labels (see terrain.column).", default=None),
        Key(
            "group",
            "text",
            "A named group of the csv file patterns that holds the terrain.",
            default=None,
            example="terrain",
        ),
        Key("from_folder", "flag", "The run's folder name is the terrain.", default=False),
        Key(
            "case",
            "choice",
            "Case of the terrain names.",
            default="lower",
            choices=("lower", "upper", "keep"),
        ),
    ),
)

_TERRAIN_COLUMN = Section(
    "terrain.column",
    "A column of per-row terrain labels (a run over several terrains).",
    (
        Key("file", "text", "A role of csv.files."),
        Key("column", "text", "The column."),
    ),
)

_TIMESTAMPS = Section(
    "timestamps",
    "What to do with imperfect timestamps; repairs warn, rejections fail the log.",
    (
        Key("duplicates", "choice", "Duplicate times.", "drop", ("drop", "reject")),
        Key("non_monotonic", "choice", "Small backward steps.", "sort", ("sort", "reject")),
        Key("nan", "choice", "Rows with NaN or inf.", "drop", ("drop", "reject")),
        Key("clock_jump", "choice", "Forward steps > max_jump_s.", "reject", ("reject", "mark")),
        Key("reorder_window_s", "positive", "Largest backward step that is sorted.", 0.5),
        Key("max_jump_s", "positive", "Largest forward step that is not a jump.", 60.0),
    ),
)

_RESAMPLE = Section(
    "resample",
    "Gap limits: source samples further apart are never interpolated across.",
    (
        Key("gap_periods", "positive", "Gap limit in source periods.", default=5),
        Key("max_gap_s", "positive", "Gap limit in seconds, for every channel.", default=None),
    ),
)

_CHECKS = Section(
    "checks",
    "Plausibility checks at ingest.",
    (
        Key(
            "gravity",
            "flag",
            "The imu's median |acceleration| must be near 9.81 m/s^2.",
            default=True,
        ),
    ),
)

_CONSTANTS = Section(
    "constants",
    "Robot constants (wheel radius, leg names...), kept with the profile for pipelines.",
    (Key("VALUE", "any", "A string, a finite number or a list of those."),),
    open="NAME",
    example="wheel_radius_m: 0.165",
)

_TYPES = Section(
    "types",
    "Message definitions (.msg text) for types a bag does not carry, by full type name.",
    (Key("DEFINITION", "text", "The .msg text."),),
    open="package/msg/Type",
)

SECTIONS: dict[str, Section] = {
    s.path: s
    for s in (
        _TOP,
        _CSV,
        _CSV_FILE,
        _CSV_TIME,
        _CHANNEL,
        _FROM,
        _FIELD,
        _BY_NAME,
        _BY_NAME_FIELD,
        _DROP,
        _TERRAIN,
        _TERRAIN_COLUMN,
        _TIMESTAMPS,
        _RESAMPLE,
        _CHECKS,
        _CONSTANTS,
        _TYPES,
    )
}


def section(path: str) -> Section:
    return SECTIONS[path]


def key(path: str, name: str) -> Key:
    return SECTIONS[path].key(name)


# --- the reference page ----------------------------------------------------------------------

_HEAD = """\
# Profile format reference

<!-- Generated by `python -m terrainlog.profiles > docs/profiles.md` from the table the
validator reads (terrainlog/profiles/keys.py); do not edit by hand. -->

A robot profile is a UTF-8 YAML file that maps one robot's source logs onto terrainlog's
canonical channels. `terrainlog profile check FILE` validates it and lists every problem at
once, each as `FILE: FIELD: PROBLEM`; `terrainlog profile reference` prints this page.
Numbers must be finite: `.nan` and `.inf` are refused
everywhere. Builtin profiles (`terrainlog profile list`) are full examples; `terrainlog profile
show NAME` prints one. Upper-case parts of a path (ROLE, CHANNEL, FIELD) are names you choose.
"""

_EXAMPLE = """\
## Example: terrain and user from the file name

```yaml
name: imu-by-user
format: csv
rate_hz: 100
csv:
  files:
    imu:
      pattern: '(?P<terrain>[a-z]+)_(?P<user>[a-z]+)_(?P<run>\\d+)\\.csv'
      time: {column: t, unit: s}
  meta: [user]          # recorded as meta.user; listing it makes any other group an error
channels:
  imu:
    from: {file: imu}
    required: true
    fields:
      linear_acceleration.x: {column: ax, unit: m/s^2}
      angular_velocity.z: {column: gz, unit: deg/s}
terrain: {group: terrain}
```

`grass_alice_01.csv` becomes log `FOLDER/grass_alice_01` with terrain `grass` and
`meta.user = alice`; `dataset create --split meta.user` then splits leave-one-user-out.

## Rate checks at ingest

Every source channel's median rate must lie in its `rate_range_hz`, and the common clock may
upsample or decimate it at most `max_rate_ratio` times. A log that breaks either fails with the
file, the channel and the measured rate; where another time unit would give a plausible rate
the message says which (e.g. `unit: ms` on a column in seconds gives 1000x the true rate). A
channel with a single source sample on a longer clock is skipped with a warning (an error when
it is required).

## Log ids

A log's id is the sha256 of the profile's text and its files' names and bytes. The same files
ingested again, from any folder, are `unchanged`: the stored log keeps its terrain and meta,
and where the terrain the files carry this time (their folder or a file-name group) differs,
ingest warns that it is not recorded.

## Terrain labels at ingest

A log's terrain (from `terrain`) and the per-row labels of a `terrain.column` are met with the
store's taxonomy (`STORE/taxonomy.yaml`) as the log is ingested: labels it lacks are added to
it as terrains, and ingest warns naming the labels and the file. `terrainlog ingest
--strict-labels` fails such a log instead, naming the labels, the taxonomy file and the
`terrainlog labels taxonomy add` command that extends it.
"""


def _table(sec: Section) -> list[str]:
    lines = [f"## `{sec.path}`", "", sec.doc, ""]
    if sec.open:
        lines += [f"Keys: any {sec.open}.", ""]
        if sec.example:
            lines += ["Example: `" + sec.example + "`", ""]
    lines += ["| key | type | default | meaning |", "|---|---|---|---|"]
    for k in sec.keys:
        doc = k.doc + (f" Example: `{k.example}`." if k.example else "")
        lines.append(f"| `{k.name}` | {k.type_text} | {k.default_text} | {doc} |")
    return [*lines, ""]


def _segments() -> list[str]:
    from terrainlog.segment.spec import KINDS as SEGMENT_KINDS

    lines = [
        "## `segments[i]`",
        "",
        "Segmentations run at ingest: a list of mappings with `kind` and that kind's keys "
        "(the segment specs of terrainlog/segment/spec.py).",
        "",
        "| kind | key | default |",
        "|---|---|---|",
    ]
    for kind, cls in SEGMENT_KINDS.items():
        default = cls()
        for f in fields(cls):
            if f.name != "kind":
                lines.append(f"| `{kind}` | `{f.name}` | `{getattr(default, f.name)!r}` |")
    return [*lines, ""]


def reference() -> str:
    """The profile format reference (docs/profiles.md), from the keys the validator reads."""
    lines = [_HEAD]
    for sec in SECTIONS.values():
        lines += _table(sec)
    lines += _segments()
    return "\n".join(lines) + "\n" + _EXAMPLE
