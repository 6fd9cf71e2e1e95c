"""Robot profiles: how one robot's source logs map onto canonical channels.

A profile is a UTF-8 YAML file. `load_profile` validates it completely before anything reads a
log. The keys, their kinds and defaults come from `keys.py` (which also writes the reference
page docs/profiles.md). Every problem is collected: one problem raises a `ProfileError` naming
the file, the field (a dotted path) and what was expected; several raise `CollectedProfileError`, a
`ProfileError` that lists them all.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from terrainlog.channels import Channel, canonical_channels
from terrainlog.errors import ProfileError
from terrainlog.profiles.keys import DEFAULT_MAX_RATE_RATIO, RATE_DEFAULTS, REQUIRED, section
from terrainlog.profiles.patterns import Pattern, PatternError, compile_pattern
from terrainlog.safe_yaml import YamlError, load_yaml
from terrainlog.segment.spec import SegmentSpec, SpecError, parse_spec
from terrainlog.units import UnitError, conversion

__all__ = [
    "BUILTIN_DIR",
    "ByName",
    "ChannelSpec",
    "CollectedProfileError",
    "CsvFileSpec",
    "DropRule",
    "FieldSpec",
    "Profile",
    "TerrainSpec",
    "TimestampPolicy",
    "builtin_profiles",
    "load_profile",
]

BUILTIN_DIR = Path(__file__).resolve().parent / "builtin"

MAX_PROFILE_BYTES = 1 << 20
SPECIAL_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))

TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0, "iso8601": 0.0}
RUN_GROUP = "run"  # the named group of csv file patterns that numbers a run (optional)


class CollectedProfileError(ProfileError):
    """Several problems of one profile, each a ProfileError; the message lists them all."""

    def __init__(self, path: str | Path, problems: list[ProfileError]) -> None:
        self.problems = problems
        lines = "\n".join(f"  {p.field}: {p.problem}" for p in problems)
        super().__init__(path, problems[0].field, f"{len(problems)} problems:\n{lines}")
        self.args = (f"{self.path}: {len(problems)} problems:\n{lines}",)

    def __str__(self) -> str:
        return str(self.args[0])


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
    match: Pattern | None = None  # only the names it fully matches

    def takes(self, name: str) -> bool:
        return self.match is None or self.match.fullmatch(name) is not None


@dataclass(frozen=True)
class DropRule:
    """Fields a message marks unknown: dropped when `when` equals `equals` in a topic's first
    message (sensor_msgs/Imu: orientation_covariance[0] == -1)."""

    when: str
    equals: float
    fields: tuple[str, ...]  # canonical field globs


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
    instance: Pattern | None = None  # names an instance from its topic: (?P<name>...)
    max_rate_ratio: float = DEFAULT_MAX_RATE_RATIO
    rate_range_hz: tuple[float, float] = (0.01, 1e6)
    drop_fields: tuple[DropRule, ...] = ()


@dataclass(frozen=True)
class CsvFileSpec:
    role: str
    pattern: Pattern
    required: bool
    time_column: str
    time_unit: str

    def run_of(self, file_name: str, groups: dict[str, str]) -> str:
        """The run a file belongs to: its pattern's `run` group, else the file's stem (each
        file a run of its own: names without a trial number)."""
        return groups["run"] if RUN_GROUP in self.pattern.groupindex else Path(file_name).stem


@dataclass(frozen=True)
class TerrainSpec:
    from_folder: bool = False
    column_file: str | None = None
    column: str | None = None
    case: Literal["lower", "upper", "keep"] = "lower"
    group: str | None = None  # a named group of the csv file patterns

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
    meta_groups: tuple[str, ...] = ()  # named file-pattern groups recorded as meta.<group>

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()


def builtin_profiles() -> dict[str, Path]:
    """Profiles shipped with terrainlog, by name."""
    return {p.stem: p for p in sorted(BUILTIN_DIR.glob("*.yaml"))}


def load_profile(name_or_path: str | Path) -> Profile:
    """Load and validate a profile given by builtin name or by path; every problem is reported."""
    builtin = builtin_profiles()
    path = builtin.get(str(name_or_path), Path(name_or_path))
    text = _read_text(path, builtin)
    try:
        raw = load_yaml(text)
    except YamlError as exc:
        raise ProfileError(path, "(yaml)", f"not valid YAML: {exc}") from exc
    return _Validator(path).run(raw, text)


def _read_text(path: Path, builtin: dict[str, Path]) -> str:
    if not path.exists():
        raise ProfileError(
            path, "(file)", f"no such profile; builtin profiles: {', '.join(builtin)}"
        )
    if not path.is_file() or _special_place(path):
        raise ProfileError(path, "(file)", "not a regular file (a folder, a FIFO or a device?)")
    try:
        with path.open("rb") as f:
            data = f.read(MAX_PROFILE_BYTES + 1)
    except OSError as exc:
        raise ProfileError(path, "(file)", f"cannot be read: {exc.strerror or exc}") from exc
    if len(data) > MAX_PROFILE_BYTES:
        raise ProfileError(
            path, "(file)", f"larger than {MAX_PROFILE_BYTES >> 20} MiB; a profile is a short text"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ProfileError(
            path,
            "(file)",
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} on line {line} cannot be decoded; "
            "save the profile as UTF-8",
        ) from exc


def _special_place(path: Path) -> bool:
    """Whether a path resolves into /proc, /sys or /dev (files there may never end)."""
    real = path.resolve()
    return any(real == root or root in real.parents for root in SPECIAL_ROOTS)


def _finite_problems(value: Any, where: str) -> Iterator[tuple[str, str]]:
    """Every NaN or infinite number in a YAML tree, with its dotted path."""
    if isinstance(value, float) and not math.isfinite(value):
        yield where, f"expected a finite number, got {value!r}"
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _finite_problems(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _finite_problems(v, f"{where}[{i}]")


class _SkipError(Exception):
    """A section could not be validated; its problem is already recorded."""


_ABSENT: Any = object()
_TOP = "(top level)"


class _Validator:
    """Validates a parsed profile against keys.py, collecting every problem it finds."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.problems: list[ProfileError] = []

    # --- problems --------------------------------------------------------------------------

    def fail(self, where: str, problem: str) -> ProfileError:
        return ProfileError(self.path, where, problem)

    def record(self, where: str, problem: str) -> None:
        self.problems.append(self.fail(where, problem))

    @contextmanager
    def collect(self) -> Iterator[None]:
        """Record a ProfileError raised inside and go on with the next part."""
        try:
            yield
        except ProfileError as exc:
            self.problems.append(exc)
        except _SkipError:
            pass

    def run(self, raw: Any, text: str) -> Profile:
        for where, problem in _finite_problems(raw, ""):
            self.record(where, problem)
        profile: Profile | None = None
        with self.collect():
            profile = self.profile(raw, text)
        problems = _unique(self.problems)
        if len(problems) == 1:
            raise problems[0]
        if problems:
            raise CollectedProfileError(self.path, problems)
        assert profile is not None
        return profile

    # --- values ----------------------------------------------------------------------------

    def mapping(self, value: Any, where: str, sec: str | None) -> dict[str, Any]:
        """A mapping; its unknown keys are recorded as problems and left out."""
        if value is None and sec is not None and where:
            value = {}
        if not isinstance(value, dict):
            raise self.fail(
                where or "(top level)", f"expected a mapping, got {type(value).__name__}"
            )
        if sec is None:
            return {str(k): v for k, v in value.items()}
        allowed = section(sec).names()
        out = {}
        for k, v in value.items():
            if str(k) in allowed:
                out[str(k)] = v
            else:
                self.record(
                    f"{where}.{k}" if where else str(k),
                    f"unknown key; expected one of: {', '.join(sorted(allowed))}",
                )
        return out

    def get(
        self, spec: dict[str, Any], sec: str, name: str, where: str, fallback: Any = _ABSENT
    ) -> Any:
        """The value of a declared key, checked by its kind, or its default."""
        k = section(sec).key(name)
        at = f"{where}.{name}" if where else name
        if name not in spec or (spec[name] is None and k.default is None):
            if fallback is not _ABSENT:
                return fallback
            if k.default is REQUIRED:
                raise self.fail(at, "required key is missing")
            return k.default
        return self.check(k.kind, k.choices, spec[name], at)

    def check(self, kind: str, choices: tuple[str, ...], value: Any, where: str) -> Any:
        if kind == "text":
            return self.text(value, where)
        if kind in ("number", "positive"):
            return self.number(value, where, positive=kind == "positive")
        if kind == "ratio":
            ratio = self.number(value, where)
            if ratio < 1:
                raise self.fail(where, f"expected a number >= 1, got {value!r}")
            return ratio
        if kind == "flag":
            return self.flag(value, where)
        if kind == "choice":
            return self.choice(value, where, choices)
        if kind == "regex":
            return self.regex(value, where)
        if kind == "rate":
            if value == "auto":
                return None
            return self.number(value, where)
        if kind == "range":
            return self.range(value, where)
        if kind == "names":
            return self.names(value, where)
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"expected a non-empty string, got {value!r}")
        return value

    def number(self, value: Any, where: str, *, positive: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(where, f"expected a finite number, got {value!r}")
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

    def regex(self, value: Any, where: str) -> Pattern:
        try:
            return compile_pattern(self.text(value, where))
        except PatternError as exc:
            raise self.fail(where, str(exc)) from exc

    def range(self, value: Any, where: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(where, f"expected [low, high], got {value!r}")
        low, high = (self.number(v, f"{where}[{i}]") for i, v in enumerate(value))
        if low >= high:
            raise self.fail(where, f"expected low < high, got {value!r}")
        return low, high

    def names(self, value: Any, where: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list of names, got {value!r}")
        if not value:
            raise self.fail(where, "expected at least one name, got an empty list")
        return tuple(self.text(v, f"{where}[{i}]") for i, v in enumerate(value))

    # --- the profile -----------------------------------------------------------------------

    def profile(self, raw: Any, text: str) -> Profile:
        top = self.mapping(raw, "", _TOP)
        for name in ("name", "format", "channels"):
            if name not in top:
                self.record(name, "required key is missing")
        fmt: str | None = None
        with self.collect():
            fmt = self.get(top, _TOP, "format", "") if "format" in top else None
        scalars = self.scalars(top)
        csv_files, csv_meta = self.csv_files(top.get("csv"), fmt)
        channels = {}
        if fmt is not None and "channels" in top:
            with self.collect():
                channels = self.channels(top["channels"], fmt, csv_files)
        terrain = TerrainSpec()
        with self.collect():
            terrain = self.terrain(top.get("terrain", {}), csv_files, fmt)
        meta_groups: tuple[str, ...] = ()
        with self.collect():
            meta_groups = self.meta_groups(csv_files, csv_meta, terrain)
        timestamps = TimestampPolicy()
        with self.collect():
            timestamps = self.timestamps(top.get("timestamps", {}))
        types: dict[str, str] = {}
        with self.collect():
            types = self.types(self.mapping(top.get("types", {}), "types", None))
        segments: tuple[SegmentSpec, ...] = ()
        with self.collect():
            segments = self.segments(top.get("segments", []))
        if self.problems:
            raise _SkipError
        return Profile(
            **scalars,
            format=fmt,  # type: ignore[arg-type]
            channels=channels,
            csv_files=csv_files,
            terrain=terrain,
            timestamps=timestamps,
            types=types,
            segments=segments,
            text=text,
            path=str(self.path),
            meta_groups=meta_groups,
        )

    def scalars(self, top: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}

        def take(key: str, name: str, sec: str, spec: dict[str, Any], **kw: Any) -> None:
            with self.collect():
                out[key] = self.get(spec, sec, name, "" if sec == _TOP else sec, **kw)

        take("name", "name", _TOP, top, fallback="")
        take("robot", "robot", _TOP, top, fallback=out.get("name", ""))
        out["description"] = str(top.get("description") or "")
        take("rate_hz", "rate_hz", _TOP, top, fallback=None)
        take("stamp", "stamp", _TOP, top)
        with self.collect():
            out["constants"] = self.constants(top.get("constants", {}))
        resample: dict[str, Any] = {}
        with self.collect():
            resample = self.mapping(top.get("resample", {}), "resample", "resample")
        take("gap_periods", "gap_periods", "resample", resample)
        take("max_gap_s", "max_gap_s", "resample", resample)
        checks: dict[str, Any] = {}
        with self.collect():
            checks = self.mapping(top.get("checks", {}), "checks", "checks")
        take("gravity_check", "gravity", "checks", checks)
        return out

    def types(self, raw: dict[str, Any]) -> dict[str, str]:
        out = {}
        for name, text in raw.items():
            from rosbags.typesys import get_types_from_msg  # where a profile has types only

            where = f"types.{name}"
            with self.collect():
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
            where = f"segments[{i}]"
            if any(True for _ in _finite_problems(item, where)):
                continue  # recorded by the finite check
            with self.collect():
                try:
                    out.append(parse_spec(item, where))
                except SpecError as exc:
                    raise self.fail(exc.field, exc.problem) from exc
        return tuple(out)

    def constants(self, raw: Any) -> dict[str, Any]:
        raw = self.mapping(raw, "constants", None)
        out: dict[str, Any] = {}
        for key, value in raw.items():
            where = f"constants.{key}"
            with self.collect():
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

    # --- csv -------------------------------------------------------------------------------

    def csv_files(
        self, raw: Any, fmt: str | None
    ) -> tuple[dict[str, CsvFileSpec], tuple[str, ...] | None]:
        if fmt != "csv":
            if raw is not None and fmt is not None:
                self.record("csv", "only profiles with format: csv may have a csv section")
            return {}, None
        if raw is None:
            self.record("csv", "required for format: csv")
            return {}, None
        try:
            sec = self.mapping(raw, "csv", "csv")
        except ProfileError as exc:
            self.problems.append(exc)
            return {}, None
        meta = None
        with self.collect():
            meta = self.get(sec, "csv", "meta", "csv")
        files = sec.get("files")
        if not isinstance(files, dict) or not files:
            self.record("csv.files", "expected a mapping of file roles")
            return {}, meta
        out = {}
        for role, raw_spec in files.items():
            with self.collect():
                out[str(role)] = self.csv_file(str(role), raw_spec)
        self.same_groups(out)
        return out, meta

    def csv_file(self, role: str, raw: Any) -> CsvFileSpec:
        where = f"csv.files.{role}"
        sec, tsec = "csv.files.ROLE", "csv.files.ROLE.time"
        spec = self.mapping(raw, where, sec)
        pattern: Pattern = self.get(spec, sec, "pattern", where)
        out = CsvFileSpec(role, pattern, True, "time", "s")
        with self.collect():
            out = replace(out, required=self.get(spec, sec, "required", where))
        with self.collect():
            time = self.mapping(spec.get("time", {}), f"{where}.time", tsec)
            with self.collect():
                out = replace(out, time_column=self.get(time, tsec, "column", f"{where}.time"))
            out = replace(out, time_unit=self.get(time, tsec, "unit", f"{where}.time"))
        return out

    def same_groups(self, files: dict[str, CsvFileSpec]) -> None:
        """Every file pattern names the same groups, so the files of one log agree. Without
        a `run` group each file is a run of its own (its stem), so one file role only."""
        specs = list(files.values())
        if len(specs) > 1 and RUN_GROUP not in specs[0].pattern.groupindex:
            self.record(
                f"csv.files.{specs[0].role}.pattern",
                f"{len(specs)} file roles ({', '.join(s.role for s in specs)}) but no named "
                "group (?P<run>...): without one each file is a run of its own, named after "
                "its stem, so the files of a run cannot be paired; add (?P<run>...) around "
                "the part of the names that a run's files share",
            )
        for spec in specs[1:]:
            if set(spec.pattern.groupindex) != set(specs[0].pattern.groupindex):
                self.record(
                    f"csv.files.{spec.role}.pattern",
                    f"its named groups ({', '.join(spec.pattern.groupindex)}) differ from those "
                    f"of csv.files.{specs[0].role}.pattern "
                    f"({', '.join(specs[0].pattern.groupindex)}); every file of a run must "
                    "name the same groups",
                )

    def meta_groups(
        self,
        files: dict[str, CsvFileSpec],
        listed: tuple[str, ...] | None,
        terrain: TerrainSpec,
    ) -> tuple[str, ...]:
        """The named groups recorded as meta.<group>: every group but run and the terrain's,
        or exactly the listed ones (then a group used by nothing is an error)."""
        spec = next(iter(files.values()), None)
        if spec is None:
            return ()  # no usable file pattern: its problem is recorded
        groups = [g for g in spec.pattern.groupindex if g != "run"]
        have = ", ".join(groups) or "none besides run"
        if terrain.group is not None and terrain.group not in groups:
            self.record(
                "terrain.group",
                f"no csv file pattern has a group named {terrain.group!r}; its groups: {have}",
            )
        if listed is None:
            return tuple(g for g in groups if g != terrain.group)
        for name in listed:
            if name == "run" or name not in groups:
                self.record(
                    "csv.meta",
                    f"{name!r} is not a named group of the file patterns (other than run); "
                    f"their groups: {have}",
                )
        as_run = (
            ""
            if RUN_GROUP in spec.pattern.groupindex
            else f", name it (?P<{RUN_GROUP}>...) if it numbers the runs"
        )
        for g in groups:
            if g not in listed and g != terrain.group:
                self.record(
                    f"csv.files.{spec.role}.pattern",
                    f"named group {g!r} is used by nothing: list it in csv.meta, use it as "
                    f"terrain.group{as_run}, or make it a plain group (...) or (?:...)",
                )
        return listed

    # --- channels --------------------------------------------------------------------------

    def channels(
        self, raw: Any, fmt: str, csv_files: dict[str, CsvFileSpec]
    ) -> dict[str, ChannelSpec]:
        known = canonical_channels()
        if not isinstance(raw, dict):
            raise self.fail("channels", f"expected a mapping, got {type(raw).__name__}")
        out = {}
        for name, spec in raw.items():
            if str(name) not in known:
                self.record(
                    f"channels.{name}",
                    f"unknown key; expected one of: {', '.join(sorted(known))}",
                )
                continue
            with self.collect():
                out[str(name)] = self.channel(str(name), spec, known[str(name)], fmt, csv_files)
        if not raw:
            raise self.fail("channels", "expected at least one channel")
        return out

    def source(
        self, spec: dict[str, Any], where: str, fmt: str, csv_files: dict[str, CsvFileSpec]
    ) -> tuple[str | None, str | None, str | None]:
        sec = "channels.CHANNEL.from"
        src = self.mapping(spec["from"], f"{where}.from", sec)
        if fmt == "csv":
            for k in ("topic", "type"):
                if k in src:
                    self.record(f"{where}.from.{k}", "only for bags; CSV channels take file")
            role = self.text(src.get("file"), f"{where}.from.file")
            if csv_files and role not in csv_files:
                raise self.fail(
                    f"{where}.from.file",
                    f"expected one of the csv.files roles: {', '.join(csv_files)}",
                )
            return role, None, None
        if "file" in src:
            self.record(f"{where}.from.file", "only for CSV; bag channels take topic or type")
        if "topic" not in src and "type" not in src:
            raise self.fail(f"{where}.from", "expected topic or type")
        topic = self.get(src, sec, "topic", f"{where}.from")
        msgtype = self.get(src, sec, "type", f"{where}.from")
        return None, topic, msgtype

    def channel(
        self, name: str, raw: Any, canon: Channel, fmt: str, csv_files: dict[str, CsvFileSpec]
    ) -> ChannelSpec:
        where = f"channels.{name}"
        sec = "channels.CHANNEL"
        spec = self.mapping(raw, where, sec)
        if "from" not in spec:
            raise self.fail(f"{where}.from", "required key is missing")
        role = topic = msgtype = None
        with self.collect():
            role, topic, msgtype = self.source(spec, where, fmt, csv_files)
        fields = self.channel_fields(spec, where, canon, fmt)
        by_name = None
        if spec.get("by_name") is not None:
            with self.collect():
                by_name = self.by_name(spec["by_name"], where, canon)
        if not fields and by_name is None and "by_name" not in spec and not spec.get("fields"):
            self.record(f"{where}.fields", "expected at least one field")
        multiple = self.get(spec, sec, "multiple", where)
        if multiple == "instances" and not all(f.name.startswith("{name}.") for f in fields):
            self.record(f"{where}.fields", "with multiple: instances, fields start with {name}.")
        enu = self.get(spec, sec, "enu", where)
        if enu and name != "gnss":
            self.record(f"{where}.enu", "only the gnss channel can derive ENU coordinates")
        instance = None
        if "instance" in spec:
            with self.collect():
                instance = self.instance(spec, where, multiple)
        low, high, ratio = RATE_DEFAULTS.get(name, (0.01, 1e6, DEFAULT_MAX_RATE_RATIO))
        drops: tuple[DropRule, ...] = ()
        with self.collect():
            drops = self.drop_rules(spec.get("drop_fields", []), where, fmt)
        return ChannelSpec(
            name=name,
            instance=instance,
            required=self.get(spec, sec, "required", where),
            file=role,
            topic=topic,
            msgtype=msgtype,
            multiple=multiple,
            fields=fields,
            by_name=by_name,
            enu=enu,
            max_gap_s=self.get(spec, sec, "max_gap_s", where),
            max_rate_ratio=self.get(spec, sec, "max_rate_ratio", where, fallback=ratio),
            rate_range_hz=self.get(spec, sec, "rate_range_hz", where, fallback=(low, high)),
            drop_fields=drops,
        )

    def channel_fields(
        self, spec: dict[str, Any], where: str, canon: Channel, fmt: str
    ) -> tuple[FieldSpec, ...]:
        out = []
        with self.collect():
            raw = self.mapping(spec.get("fields", {}), f"{where}.fields", None)
            for fname, fspec in raw.items():
                with self.collect():
                    out.append(self.field(f"{where}.fields.{fname}", fname, fspec, canon, fmt))
        return tuple(out)

    def instance(self, spec: dict[str, Any], where: str, multiple: str) -> Pattern:
        if multiple != "instances":
            raise self.fail(f"{where}.instance", "only with multiple: instances")
        instance: Pattern = self.get(spec, "channels.CHANNEL", "instance", where)
        if "name" not in instance.groupindex:
            raise self.fail(f"{where}.instance", "expected a named group (?P<name>...)")
        return instance

    def drop_rules(self, raw: Any, where: str, fmt: str) -> tuple[DropRule, ...]:
        where = f"{where}.drop_fields"
        if not isinstance(raw, list):
            raise self.fail(where, f"expected a list, got {type(raw).__name__}")
        if raw and fmt != "bag":
            raise self.fail(where, "only for bags")
        sec = "channels.CHANNEL.drop_fields[i]"
        out = []
        for i, item in enumerate(raw):
            at = f"{where}[{i}]"
            with self.collect():
                rule = self.mapping(item, at, sec)
                out.append(
                    DropRule(
                        when=self.get(rule, sec, "when", at),
                        equals=self.get(rule, sec, "equals", at),
                        fields=self.get(rule, sec, "fields", at),
                    )
                )
        return tuple(out)

    def field(self, where: str, name: str, raw: Any, canon: Channel, fmt: str) -> FieldSpec:
        key = "column" if fmt == "csv" else "path"
        spec = self.mapping(raw, where, "channels.CHANNEL.fields.FIELD")
        other = "path" if fmt == "csv" else "column"
        if other in spec:
            raise self.fail(f"{where}.{other}", f"not for format: {fmt}; use {key}")
        concrete = name.replace("{name}", "x")
        target = canon.unit_of(concrete)
        if target is None:
            raise self.fail(
                where,
                f"not a field of channel {canon.name}; expected one of: {', '.join(canon.fields)}",
            )
        return self.converted(where, name, spec, key, target, sec="channels.CHANNEL.fields.FIELD")

    def converted(
        self, where: str, name: str, spec: dict[str, Any], key: str, target: str, *, sec: str
    ) -> FieldSpec:
        unit = self.get(spec, sec, "unit", where, fallback=target) if "unit" in spec else target
        try:
            factor = conversion(unit, target)
        except UnitError as exc:
            raise self.fail(f"{where}.unit", str(exc)) from exc
        scale = self.get(spec, sec, "scale", where)
        offset = self.get(spec, sec, "offset", where)
        return FieldSpec(
            name=name,
            source=self.text(spec.get(key), f"{where}.{key}"),
            unit=unit,
            factor=factor * scale,
            offset=offset,
        )

    def by_name(self, raw: Any, where: str, canon: Channel) -> ByName:
        where = f"{where}.by_name"
        sec = "channels.CHANNEL.by_name"
        spec = self.mapping(raw, where, sec)
        fields_raw = self.mapping(spec.get("fields"), f"{where}.fields", None)
        fields = []
        fsec = "channels.CHANNEL.by_name.fields.SUFFIX"
        for suffix, fspec in fields_raw.items():
            fwhere = f"{where}.fields.{suffix}"
            with self.collect():
                target = canon.unit_of(f"x.{suffix}")
                if target is None:
                    raise self.fail(fwhere, f"not a per-name field of channel {canon.name}")
                fields.append(
                    self.converted(
                        fwhere, suffix, self.mapping(fspec, fwhere, fsec), "path", target, sec=fsec
                    )
                )
        return ByName(
            names=self.get(spec, sec, "names", where),
            fields=tuple(fields),
            match=self.get(spec, sec, "match", where),
        )

    # --- terrain, timestamps ---------------------------------------------------------------

    def terrain(self, raw: Any, csv_files: dict[str, CsvFileSpec], fmt: str | None) -> TerrainSpec:
        sec = "terrain"
        spec = self.mapping(raw, "terrain", sec)
        column_file = column = None
        if spec.get("column") is not None:
            col = self.mapping(spec["column"], "terrain.column", "terrain.column")
            column_file = self.get(col, "terrain.column", "file", "terrain.column")
            if csv_files and column_file not in csv_files:
                raise self.fail("terrain.column.file", f"expected one of: {', '.join(csv_files)}")
            column = self.get(col, "terrain.column", "column", "terrain.column")
        group = self.get(spec, sec, "group", "terrain")
        if group is not None and fmt == "bag":
            raise self.fail("terrain.group", "only for format: csv (a group of a file pattern)")
        return TerrainSpec(
            from_folder=self.get(spec, sec, "from_folder", "terrain"),
            column_file=column_file,
            column=column,
            case=self.get(spec, sec, "case", "terrain"),
            group=group,
        )

    def timestamps(self, raw: Any) -> TimestampPolicy:
        spec = self.mapping(raw, "timestamps", "timestamps")
        values = {}
        for name in section("timestamps").names():
            with self.collect():
                values[name] = self.get(spec, "timestamps", name, "timestamps")
        return TimestampPolicy(**values)


def _unique(problems: list[ProfileError]) -> list[ProfileError]:
    seen: set[tuple[str, str]] = set()
    out = []
    for p in problems:
        if (p.field, p.problem) not in seen:
            seen.add((p.field, p.problem))
            out.append(p)
    return out
