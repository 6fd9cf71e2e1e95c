"""Robot profiles: how one robot's source logs map onto canonical channels.

A profile is a YAML file. `load_profile` validates it completely before anything reads a log,
and every error names the file, the field (as a dotted path) and what was expected.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from terrainlog.channels import Channel, canonical_channels
from terrainlog.errors import ProfileError
from terrainlog.segment.spec import SegmentSpec, SpecError, parse_spec
from terrainlog.units import UnitError, conversion

__all__ = [
    "BUILTIN_DIR",
    "ByName",
    "ChannelSpec",
    "CsvFileSpec",
    "FieldSpec",
    "Profile",
    "TerrainSpec",
    "TimestampPolicy",
    "builtin_profiles",
    "load_profile",
]

BUILTIN_DIR = Path(__file__).resolve().parent / "builtin"

TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0, "iso8601": 0.0}


@dataclass(frozen=True)
class FieldSpec:
    """One source value feeding one canonical field: a CSV column or a message path."""

    name: str
    source: str  # column name (csv) or attribute path (messages), e.g. wrench.force.x
    unit: str
    factor: float  # multiply the source value by this (unit conversion times scale)
    offset: float = 0.0


@dataclass(frozen=True)
class ByName:
    """Fields built from parallel arrays keyed by a name list (sensor_msgs/JointState)."""

    names: str
    fields: tuple[FieldSpec, ...]  # name is the suffix, e.g. "position"


@dataclass(frozen=True)
class ChannelSpec:
    """Where one canonical channel comes from in a source."""

    name: str
    required: bool
    file: str | None = None  # csv: the file role
    topic: str | None = None  # bags: an exact topic
    msgtype: str | None = None  # bags: a message type
    multiple: Literal["first", "instances", "error"] = "first"
    fields: tuple[FieldSpec, ...] = ()
    by_name: ByName | None = None
    enu: bool = False
    max_gap_s: float | None = None
    instance: re.Pattern[str] | None = None  # names an instance from its topic: (?P<name>...)


@dataclass(frozen=True)
class CsvFileSpec:
    role: str
    pattern: re.Pattern[str]
    required: bool
    time_column: str
    time_unit: str


@dataclass(frozen=True)
class TerrainSpec:
    from_folder: bool = False
    column_file: str | None = None
    column: str | None = None
    case: Literal["lower", "upper", "keep"] = "lower"

    def normalise(self, name: str) -> str:
        name = name.strip()
        if self.case == "lower":
            return name.lower()
        if self.case == "upper":
            return name.upper()
        return name


@dataclass(frozen=True)
class TimestampPolicy:
    """What to do with imperfect timestamps. Repairs warn; rejections fail the log."""

    duplicates: Literal["drop", "reject"] = "drop"
    non_monotonic: Literal["sort", "reject"] = "sort"
    nan: Literal["drop", "reject"] = "drop"
    clock_jump: Literal["reject", "mark"] = "reject"
    reorder_window_s: float = 0.5
    max_jump_s: float = 60.0


@dataclass(frozen=True)
class Profile:
    name: str
    robot: str
    description: str
    format: Literal["csv", "bag"]
    rate_hz: float | None  # None: the fastest source channel
    stamp: Literal["header", "log"]
    gap_periods: float
    max_gap_s: float | None
    gravity_check: bool
    constants: dict[str, Any]
    channels: dict[str, ChannelSpec]
    csv_files: dict[str, CsvFileSpec]
    terrain: TerrainSpec
    timestamps: TimestampPolicy
    types: dict[str, str]
    segments: tuple[SegmentSpec, ...]
    text: str = field(repr=False)
    path: str = ""

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()


def builtin_profiles() -> dict[str, Path]:
    """Profiles shipped with terrainlog, by name."""
    return {p.stem: p for p in sorted(BUILTIN_DIR.glob("*.yaml"))}


def load_profile(name_or_path: str | Path) -> Profile:
    """Load and validate a profile given by builtin name or by path."""
    builtin = builtin_profiles()
    path = builtin.get(str(name_or_path), Path(name_or_path))
    if not path.is_file():
        raise ProfileError(
            path, "(file)", f"no such profile; builtin profiles: {', '.join(builtin)}"
        )
    text = path.read_text()
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ProfileError(path, "(yaml)", f"not valid YAML: {exc}") from exc
    return _Validator(path).profile(raw, text)


class _Validator:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, problem: str) -> ProfileError:
        return ProfileError(self.path, where, problem)

    def mapping(self, value: Any, where: str, allowed: set[str]) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, f"expected a mapping, got {type(value).__name__}")
        unknown = sorted(set(map(str, value)) - allowed)
        if unknown:
            raise self.fail(
                f"{where}.{unknown[0]}" if where else unknown[0],
                f"unknown key; expected one of: {', '.join(sorted(allowed))}",
            )
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"expected a non-empty string, got {value!r}")
        return value

    def number(self, value: Any, where: str, *, positive: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"expected a number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(where, f"expected a positive number, got {value!r}")
        return float(value)

    def flag(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, f"expected true or false, got {value!r}")
        return value

    def choice(self, value: Any, where: str, options: tuple[str, ...]) -> Any:
        if value not in options:
            raise self.fail(where, f"expected one of {', '.join(options)}, got {value!r}")
        return value

    def profile(self, raw: Any, text: str) -> Profile:
        top = self.mapping(
            raw,
            "",
            {
                "name",
                "robot",
                "description",
                "format",
                "rate_hz",
                "stamp",
                "constants",
                "csv",
                "channels",
                "terrain",
                "timestamps",
                "resample",
                "checks",
                "types",
                "segments",
            },
        )
        for key in ("name", "format", "channels"):
            if key not in top:
                raise self.fail(key, "required key is missing")
        fmt = self.choice(top["format"], "format", ("csv", "bag"))
        rate = top.get("rate_hz", "auto")
        rate_hz = None if rate == "auto" else self.number(rate, "rate_hz")
        resample = self.mapping(top.get("resample", {}), "resample", {"gap_periods", "max_gap_s"})
        checks = self.mapping(top.get("checks", {}), "checks", {"gravity"})
        csv_files = self.csv_files(top.get("csv"), fmt)
        channels = self.channels(top["channels"], fmt, csv_files)
        types = self.mapping(top.get("types", {}), "types", set(map(str, top.get("types") or {})))
        return Profile(
            name=self.text(top["name"], "name"),
            robot=self.text(top.get("robot", top["name"]), "robot"),
            description=str(top.get("description", "")),
            format=fmt,
            rate_hz=rate_hz,
            stamp=self.choice(top.get("stamp", "header"), "stamp", ("header", "log")),
            gap_periods=self.number(resample.get("gap_periods", 5), "resample.gap_periods"),
            max_gap_s=(
                self.number(resample["max_gap_s"], "resample.max_gap_s")
                if resample.get("max_gap_s") is not None
                else None
            ),
            gravity_check=self.flag(checks.get("gravity", True), "checks.gravity"),
            constants=self.constants(top.get("constants", {})),
            channels=channels,
            csv_files=csv_files,
            terrain=self.terrain(top.get("terrain", {}), csv_files),
            timestamps=self.timestamps(top.get("timestamps", {})),
            types=self.types(types),
            segments=self.segments(top.get("segments", [])),
            text=text,
            path=str(self.path),
        )

    def types(self, raw: dict[str, Any]) -> dict[str, str]:
        from rosbags.typesys import get_types_from_msg

        out = {}
        for name, text in raw.items():
            where = f"types.{name}"
            definition = self.text(text, where)
            if not re.fullmatch(r"[A-Za-z]\w*/msg/[A-Za-z]\w*", str(name)):
                raise self.fail(where, "expected a type name like my_msgs/msg/Foot")
            try:
                get_types_from_msg(definition, str(name))
            except Exception as exc:  # rosbags raises several kinds on a bad definition
                raise self.fail(where, f"not a valid message definition: {exc}") from exc
            out[str(name)] = definition
        return out

    def segments(self, raw: Any) -> tuple[SegmentSpec, ...]:
        if not isinstance(raw, list):
            raise self.fail("segments", f"expected a list, got {type(raw).__name__}")
        out = []
        for i, item in enumerate(raw):
            try:
                out.append(parse_spec(item, f"segments[{i}]"))
            except SpecError as exc:
                raise self.fail(exc.field, exc.problem) from exc
        return tuple(out)

    def constants(self, raw: Any) -> dict[str, Any]:
        raw = self.mapping(raw, "constants", set(map(str, raw)) if isinstance(raw, dict) else set())
        out: dict[str, Any] = {}
        for key, value in raw.items():
            where = f"constants.{key}"
            if isinstance(value, list):
                out[key] = [
                    self.text(v, where)
                    if isinstance(v, str)
                    else self.number(v, where, positive=False)
                    for v in value
                ]
            elif isinstance(value, str):
                out[key] = value
            else:
                out[key] = self.number(value, where, positive=False)
        return out

    def csv_files(self, raw: Any, fmt: str) -> dict[str, CsvFileSpec]:
        if fmt != "csv":
            if raw is not None:
                raise self.fail("csv", "only profiles with format: csv may have a csv section")
            return {}
        if raw is None:
            raise self.fail("csv", "required for format: csv")
        section = self.mapping(raw, "csv", {"files"})
        files = section.get("files")
        if not isinstance(files, dict) or not files:
            raise self.fail("csv.files", "expected a mapping of file roles")
        out = {}
        for role, raw_spec in files.items():
            where = f"csv.files.{role}"
            spec = self.mapping(raw_spec, where, {"pattern", "required", "time"})
            try:
                pattern = re.compile(self.text(spec.get("pattern"), f"{where}.pattern"))
            except re.error as exc:
                raise self.fail(
                    f"{where}.pattern", f"not a valid regular expression: {exc}"
                ) from exc
            if "run" not in pattern.groupindex:
                raise self.fail(f"{where}.pattern", "expected a named group (?P<run>...)")
            time = self.mapping(spec.get("time", {}), f"{where}.time", {"column", "unit"})
            out[str(role)] = CsvFileSpec(
                role=str(role),
                pattern=pattern,
                required=self.flag(spec.get("required", True), f"{where}.required"),
                time_column=self.text(time.get("column", "time"), f"{where}.time.column"),
                time_unit=self.choice(
                    time.get("unit", "s"), f"{where}.time.unit", tuple(TIME_UNITS)
                ),
            )
        return out

    def channels(
        self, raw: Any, fmt: str, csv_files: dict[str, CsvFileSpec]
    ) -> dict[str, ChannelSpec]:
        known = canonical_channels()
        raw = self.mapping(raw, "channels", set(known))
        if not raw:
            raise self.fail("channels", "expected at least one channel")
        return {
            str(name): self.channel(str(name), spec, known[str(name)], fmt, csv_files)
            for name, spec in raw.items()
        }

    def channel(
        self, name: str, raw: Any, canon: Channel, fmt: str, csv_files: dict[str, CsvFileSpec]
    ) -> ChannelSpec:
        where = f"channels.{name}"
        spec = self.mapping(
            raw,
            where,
            {"from", "required", "multiple", "fields", "by_name", "enu", "max_gap_s", "instance"},
        )
        if "from" not in spec:
            raise self.fail(f"{where}.from", "required key is missing")
        if fmt == "csv":
            src = self.mapping(spec["from"], f"{where}.from", {"file"})
            role = self.text(src.get("file"), f"{where}.from.file")
            if role not in csv_files:
                raise self.fail(
                    f"{where}.from.file",
                    f"expected one of the csv.files roles: {', '.join(csv_files)}",
                )
            topic = msgtype = None
        else:
            src = self.mapping(spec["from"], f"{where}.from", {"topic", "type"})
            if not src:
                raise self.fail(f"{where}.from", "expected topic or type")
            role = None
            topic = self.text(src["topic"], f"{where}.from.topic") if "topic" in src else None
            msgtype = self.text(src["type"], f"{where}.from.type") if "type" in src else None
        fields = tuple(
            self.field(f"{where}.fields.{fname}", str(fname), fspec, canon, fmt)
            for fname, fspec in self.mapping(
                spec.get("fields", {}), f"{where}.fields", set(map(str, spec.get("fields") or {}))
            ).items()
        )
        by_name = self.by_name(spec.get("by_name"), where, canon) if "by_name" in spec else None
        if not fields and by_name is None:
            raise self.fail(f"{where}.fields", "expected at least one field")
        multiple = self.choice(
            spec.get("multiple", "first"), f"{where}.multiple", ("first", "instances", "error")
        )
        if multiple == "instances" and not all(f.name.startswith("{name}.") for f in fields):
            raise self.fail(
                f"{where}.fields", "with multiple: instances, fields start with {name}."
            )
        enu = self.flag(spec.get("enu", False), f"{where}.enu")
        if enu and name != "gnss":
            raise self.fail(f"{where}.enu", "only the gnss channel can derive ENU coordinates")
        instance = None
        if "instance" in spec:
            if multiple != "instances":
                raise self.fail(f"{where}.instance", "only with multiple: instances")
            try:
                instance = re.compile(self.text(spec["instance"], f"{where}.instance"))
            except re.error as exc:
                raise self.fail(
                    f"{where}.instance", f"not a valid regular expression: {exc}"
                ) from exc
            if "name" not in instance.groupindex:
                raise self.fail(f"{where}.instance", "expected a named group (?P<name>...)")
        return ChannelSpec(
            name=name,
            instance=instance,
            required=self.flag(spec.get("required", False), f"{where}.required"),
            file=role,
            topic=topic,
            msgtype=msgtype,
            multiple=multiple,
            fields=fields,
            by_name=by_name,
            enu=enu,
            max_gap_s=(
                self.number(spec["max_gap_s"], f"{where}.max_gap_s")
                if "max_gap_s" in spec
                else None
            ),
        )

    def field(self, where: str, name: str, raw: Any, canon: Channel, fmt: str) -> FieldSpec:
        key = "column" if fmt == "csv" else "path"
        spec = self.mapping(raw, where, {key, "unit", "scale", "offset"})
        concrete = name.replace("{name}", "x")
        target = canon.unit_of(concrete)
        if target is None:
            raise self.fail(
                where,
                f"not a field of channel {canon.name}; expected one of: {', '.join(canon.fields)}",
            )
        return self.converted(where, name, spec, key, target)

    def converted(
        self, where: str, name: str, spec: dict[str, Any], key: str, target: str
    ) -> FieldSpec:
        unit = self.text(spec.get("unit", target), f"{where}.unit")
        try:
            factor = conversion(unit, target)
        except UnitError as exc:
            raise self.fail(f"{where}.unit", str(exc)) from exc
        scale = self.number(spec.get("scale", 1.0), f"{where}.scale", positive=False)
        offset = self.number(spec.get("offset", 0.0), f"{where}.offset", positive=False)
        return FieldSpec(
            name=name,
            source=self.text(spec.get(key), f"{where}.{key}"),
            unit=unit,
            factor=factor * scale,
            offset=offset,
        )

    def by_name(self, raw: Any, where: str, canon: Channel) -> ByName:
        where = f"{where}.by_name"
        spec = self.mapping(raw, where, {"names", "fields"})
        fields_raw = self.mapping(
            spec.get("fields"), f"{where}.fields", set(map(str, spec.get("fields") or {}))
        )
        fields = []
        for suffix, fspec in fields_raw.items():
            fwhere = f"{where}.fields.{suffix}"
            target = canon.unit_of(f"x.{suffix}")
            if target is None:
                raise self.fail(fwhere, f"not a per-name field of channel {canon.name}")
            fields.append(
                self.converted(
                    fwhere,
                    str(suffix),
                    self.mapping(fspec, fwhere, {"path", "unit", "scale", "offset"}),
                    "path",
                    target,
                )
            )
        return ByName(
            names=self.text(spec.get("names", "name"), f"{where}.names"), fields=tuple(fields)
        )

    def terrain(self, raw: Any, csv_files: dict[str, CsvFileSpec]) -> TerrainSpec:
        spec = self.mapping(raw, "terrain", {"from_folder", "column", "case"})
        column_file = column = None
        if "column" in spec:
            col = self.mapping(spec["column"], "terrain.column", {"file", "column"})
            column_file = self.text(col.get("file"), "terrain.column.file")
            if column_file not in csv_files:
                raise self.fail("terrain.column.file", f"expected one of: {', '.join(csv_files)}")
            column = self.text(col.get("column"), "terrain.column.column")
        return TerrainSpec(
            from_folder=self.flag(spec.get("from_folder", False), "terrain.from_folder"),
            column_file=column_file,
            column=column,
            case=self.choice(spec.get("case", "lower"), "terrain.case", ("lower", "upper", "keep")),
        )

    def timestamps(self, raw: Any) -> TimestampPolicy:
        spec = self.mapping(
            raw,
            "timestamps",
            {"duplicates", "non_monotonic", "nan", "clock_jump", "reorder_window_s", "max_jump_s"},
        )
        default = TimestampPolicy()
        return TimestampPolicy(
            duplicates=self.choice(
                spec.get("duplicates", default.duplicates),
                "timestamps.duplicates",
                ("drop", "reject"),
            ),
            non_monotonic=self.choice(
                spec.get("non_monotonic", default.non_monotonic),
                "timestamps.non_monotonic",
                ("sort", "reject"),
            ),
            nan=self.choice(spec.get("nan", default.nan), "timestamps.nan", ("drop", "reject")),
            clock_jump=self.choice(
                spec.get("clock_jump", default.clock_jump),
                "timestamps.clock_jump",
                ("reject", "mark"),
            ),
            reorder_window_s=self.number(
                spec.get("reorder_window_s", default.reorder_window_s),
                "timestamps.reorder_window_s",
            ),
            max_jump_s=self.number(
                spec.get("max_jump_s", default.max_jump_s), "timestamps.max_jump_s"
            ),
        )
