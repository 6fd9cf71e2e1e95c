"""Bags and MCAP files: ROS 1 .bag, rosbag2 folders (sqlite3 or mcap storage, split or not),
and plain MCAP files with CDR (ros2msg or ros2idl schemas), ROS 1 (ros1msg) or JSON messages.

Messages stream through: only the rows of the mapped channels are kept, and those spill to
disk past a limit, so memory stays bounded whatever the size of the bag. ROS 1 bags and
rosbag2 folders are read with rosbags; plain MCAP files with the mcap package, decoding each
channel by its own message encoding, so JSON and CDR channels may share a file.
"""

from __future__ import annotations

import json
import math
import operator
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt
from mcap.reader import McapReader, NonSeekingReader, make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from terrainlog.channels import channel as canonical
from terrainlog.errors import ProfileError, SourceError
from terrainlog.ingest.readers.base import ReadResult
from terrainlog.ingest.series import RawSeries, SeriesBuilder
from terrainlog.ingest.sources import SourceLog
from terrainlog.profiles import ChannelSpec, FieldSpec, Profile
from terrainlog.safe_yaml import YamlError, load_yaml

__all__ = ["read_bag_log"]

DEFAULT_STORE = {"ros1": Stores.ROS1_NOETIC, "ros2": Stores.ROS2_HUMBLE}
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Topic:
    key: int
    topic: str
    msgtype: str
    count: int | None  # messages by the file's index; None where the file does not say
    is_json: bool = False


Getter = Callable[[Any], Any]
Messages = Callable[[set[int]], Iterator[tuple[int, int, Any]]]


def _normal_type(name: str) -> str:
    """ROS 1 and ROS 2 spellings of a message type alike: sensor_msgs/Imu -> sensor_msgs/msg/Imu."""
    parts = name.replace("::", "/").split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


def _getter(path: str, is_json: bool) -> Getter:
    tokens = []
    for token in path.split("."):
        m = re.fullmatch(r"([A-Za-z_]\w*)(?:\[(\d+)\])?", token)
        if m is None:
            raise ValueError(f"bad field path {path!r}")
        tokens.append((m[1], None if m[2] is None else int(m[2])))
    if not is_json and all(i is None for _, i in tokens):
        return operator.attrgetter(path)

    def get(obj: Any) -> Any:
        for name, index in tokens:
            obj = obj[name] if is_json else getattr(obj, name)
            if index is not None:
                obj = obj[index]
        return obj

    return get


def _instance(topic: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", topic.strip("/")) or "root"


FIELD_ERRORS = (AttributeError, KeyError, IndexError, TypeError, ValueError)


class _Extractor:
    """Turns the messages of one topic into rows of one channel."""

    def __init__(
        self, spec: ChannelSpec, topic: Topic, instance: str | None, profile: Profile
    ) -> None:
        self.spec = spec
        self.topic = topic
        self.is_json = topic.is_json
        self.fields: list[str] = []
        self._getters: list[Getter] = []
        self._sources: list[str] = []
        self._factors: list[tuple[float, float]] = []
        self._names_of: Getter | None = None
        self._by_name: list[tuple[str, FieldSpec, Getter]] = []
        self._index_cache: dict[tuple[str, ...], list[int]] = {}
        self.dropped: list[str] = []  # fields the first message marked unknown
        # A categorical channel (source_label) reads text, e.g. std_msgs/String's data: each
        # distinct label gets a code in order of appearance; empty text is -1 (unlabelled).
        self.categorical = canonical(spec.name).categorical
        self.labels: dict[str, int] = {}
        where = f"channels.{spec.name}.fields"
        for f in spec.fields:
            self.fields.append(f.name.replace("{name}", instance or ""))
            self._getters.append(
                _field_getter(f.source, self.is_json, profile, f"{where}.{f.name}")
            )
            self._sources.append(f.source)
            self._factors.append((f.factor, f.offset))
        self._profile = profile
        plain = not self.is_json and all("[" not in src for src in self._sources)
        self._all: Getter | None = (
            operator.attrgetter(*self._sources) if plain and self._sources else None
        )

    def fail(self, path: Path, exc: Exception, msg: Any) -> SourceError:
        return SourceError(
            path,
            f"topic {self.topic.topic} ({self.topic.msgtype}) lacks a field that the profile's "
            f"channel {self.spec.name} reads{self._culprit(msg)}: {type(exc).__name__}: {exc}",
        )

    def _culprit(self, msg: Any) -> str:
        """The first field path of the profile that this message cannot give."""
        by_name = self.spec.by_name
        paths = [*self._sources, *([by_name.names] if by_name else [])]
        paths += [f.source for f in by_name.fields] if by_name else []
        for source in paths:
            try:
                _getter(source, self.is_json)(msg)
            except FIELD_ERRORS:
                return f" ({source})"
        return ""

    def start(self, msg: Any, path: Path) -> None:
        """Fix the field list from the first message: JointState names its joints there, and
        a message may mark fields unknown (the profile's drop_fields)."""
        by_name = self.spec.by_name
        if by_name is not None:
            where = f"channels.{self.spec.name}.by_name"
            self._names_of = _field_getter(by_name.names, self.is_json, self._profile, where)
            try:
                names = [str(n) for n in self._names_of(msg) if by_name.takes(str(n))]
                for name in names:
                    for f in by_name.fields:
                        getter = _field_getter(f.source, self.is_json, self._profile, where)
                        if len(getter(msg)) == len(self._names_of(msg)):  # empty: unpublished
                            self.fields.append(f"{name}.{f.name}")
                            self._by_name.append((name, f, getter))
            except FIELD_ERRORS as exc:
                raise self.fail(path, exc, msg) from exc
        self._drop_unknown(msg)

    def _drop_unknown(self, msg: Any) -> None:
        """Leave out the fields the first message marks unknown."""
        doomed: set[str] = set()
        for i, rule in enumerate(self.spec.drop_fields):
            where = f"channels.{self.spec.name}.drop_fields[{i}].when"
            try:
                value = float(_field_getter(rule.when, self.is_json, self._profile, where)(msg))
            except FIELD_ERRORS:
                continue  # the message has no such field: nothing is marked unknown
            if value == rule.equals:
                doomed |= {f for f in self.fields if any(fnmatchcase(f, g) for g in rule.fields)}
        if not doomed:
            return
        self.dropped = sorted(doomed)
        plain = len(self._getters)
        keep = [i for i in range(plain) if self.fields[i] not in doomed]
        self._getters = [self._getters[i] for i in keep]
        self._sources = [self._sources[i] for i in keep]
        self._factors = [self._factors[i] for i in keep]
        named = [j for j in range(len(self._by_name)) if self.fields[plain + j] not in doomed]
        self.fields = [self.fields[i] for i in keep] + [self.fields[plain + j] for j in named]
        self._by_name = [self._by_name[j] for j in named]
        plain_paths = not self.is_json and all("[" not in src for src in self._sources)
        self._all = operator.attrgetter(*self._sources) if plain_paths and self._sources else None

    def scale_offset(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Unit factors and offsets of every field, applied to whole chunks of rows."""
        pairs = [*self._factors, *((f.factor, f.offset) for _, f, _ in self._by_name)]
        return (
            np.array([a for a, _ in pairs], dtype=np.float64),
            np.array([b for _, b in pairs], dtype=np.float64),
        )

    def row(self, msg: Any, path: Path) -> list[float]:
        """The raw (unconverted) values of one message, in field order."""
        try:
            if self.categorical:
                return [self._code(g(msg)) for g in self._getters]
            if self._all is not None:  # every path plain: one C-level attrgetter call
                got = self._all(msg)
                out = list(map(float, got)) if len(self._getters) > 1 else [float(got)]
            elif not self._getters:
                out = []
            else:
                out = [float(g(msg)) for g in self._getters]
            if self._names_of is not None:
                out.extend(self._named(msg))
        except FIELD_ERRORS as exc:
            raise self.fail(path, exc, msg) from exc
        return out

    def _code(self, value: Any) -> float:
        label = self._profile.terrain.normalise(str(value))
        if not label:
            return -1.0
        return float(self.labels.setdefault(label, len(self.labels)))

    def _named(self, msg: Any) -> list[float]:
        assert self._names_of is not None
        names = tuple(self._names_of(msg))
        index = self._index_cache.get(names)
        if index is None:
            where = {str(n): i for i, n in enumerate(names)}
            index = [where.get(name, -1) for name, _, _ in self._by_name]
            self._index_cache[names] = index
        out = []
        for (_, _f, getter), i in zip(self._by_name, index, strict=True):
            array = getter(msg)
            out.append(float(array[i]) if 0 <= i < len(array) else math.nan)
        return out


def _field_getter(source: str, is_json: bool, profile: Profile, where: str) -> Getter:
    try:
        return _getter(source, is_json)
    except ValueError as exc:
        raise ProfileError(
            profile.path or profile.name, where, f"{exc}; expected e.g. wrench.force.x or name[0]"
        ) from exc


def _part(obj: Any, *names: str) -> Any:
    for name in names:
        value = obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)
        if value is not None:
            return value
    return None


def _stamp_ns(msg: Any, log_ns: int) -> int:
    """The header stamp of a message, or its log time when it has none (or a zero stamp)."""
    try:  # the common case first: a decoded ROS message with a std_msgs/Header
        stamp = msg.header.stamp
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    except AttributeError:
        return _stamp_any(msg, log_ns)
    return ns if ns > 0 else log_ns


def _stamp_any(msg: Any, log_ns: int) -> int:
    """_stamp_ns for JSON messages and other spellings of a stamp (secs, nsec, nsecs)."""
    header = _part(msg, "header")
    stamp = None if header is None else _part(header, "stamp")
    if stamp is None:
        return log_ns
    try:
        sec = int(_part(stamp, "sec", "secs") or 0)
        nsec = int(_part(stamp, "nanosec", "nsec", "nsecs") or 0)
    except (TypeError, ValueError):
        return log_ns
    ns = sec * 1_000_000_000 + nsec
    return ns if ns > 0 else log_ns


# --- message types ---------------------------------------------------------------------------


def _add_missing_types(store: Typestore, needed: set[str], profile: Profile, ros: str) -> None:
    """Types a log does not define come from the profile, then from the default typestore."""
    if needed <= set(store.types):
        return
    given: dict[str, Any] = {}
    for name, text in profile.types.items():
        try:
            given.update(get_types_from_msg(text, _normal_type(name)))
        except Exception as exc:
            raise ProfileError(
                profile.path or profile.name,
                f"types.{name}",
                f"not a valid message definition: {type(exc).__name__}: {exc}",
            ) from exc
    store.register({k: v for k, v in given.items() if k not in store.fielddefs})
    if needed - set(store.types):
        default = get_typestore(DEFAULT_STORE[ros])
        store.register({k: v for k, v in default.fielddefs.items() if k not in store.fielddefs})


def _unknown_type(path: Path, topic: str, msgtype: str, ros: str) -> SourceError:
    store = "ROS 1 noetic" if ros == "ros1" else "ROS 2 humble"
    return SourceError(
        path,
        f"topic {topic} has message type {msgtype}, which the log does not define and "
        f"neither the profile's types nor the {store} typestore knows; add its definition "
        f"(the .msg text) under types: {msgtype} in the profile",
    )


def _reason(exc: BaseException) -> str:
    text = "; ".join(str(a) for a in exc.args if str(a)) if exc.args else ""
    return text or type(exc).__name__


def _describe(kind: str) -> str:
    return {"ros1": "a ROS 1 bag", "rosbag2": "a rosbag2 bag", "mcap": "an MCAP file"}.get(
        kind, kind
    )


# --- ROS 1 bags and rosbag2 folders, through rosbags -----------------------------------------


def _storage_files(log: SourceLog) -> list[Path]:
    """The files whose bytes rosbags will read: the bag, or the rosbag2 folder's storage files."""
    if log.kind != "rosbag2":
        return [log.path]
    return [p for p in log.files() if p.name != "metadata.yaml"]


def _check_metadata_text(log: SourceLog) -> None:
    """rosbags would quote the whole file on a decoding error: name the byte and line."""
    meta = log.path / "metadata.yaml"
    if log.kind != "rosbag2" or not meta.is_file():
        return
    data = meta.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise SourceError(
            meta,
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} on line {line} cannot be decoded, "
            "so the bag's metadata cannot be read (`ros2 bag reindex` on its folder rewrites it)",
        ) from exc
    try:  # before rosbags reads it: its YAML loader would expand an alias bomb
        load_yaml(text)
    except YamlError as exc:
        raise SourceError(meta, f"not valid YAML: {exc}") from exc


def _check_not_empty(log: SourceLog) -> None:
    _check_metadata_text(log)
    for path in _storage_files(log):
        if path.is_file() and path.stat().st_size == 0:
            raise SourceError(path, f"the file is empty (0 bytes), so not {_describe(log.kind)}")


@contextmanager
def _open_rosbags(log: SourceLog, profile: Profile) -> Iterator[tuple[list[Topic], Messages]]:
    _check_not_empty(log)
    ros = "ros1" if log.kind == "ros1" else "ros2"
    try:
        reader = AnyReader([log.path], default_typestore=get_typestore(DEFAULT_STORE[ros]))
        reader.open()
    except Exception as exc:  # rosbags raises many kinds on a damaged file; all mean the same
        raise SourceError(
            log.path,
            f"cannot open as {_describe(log.kind)} (damaged, truncated or not a bag?): "
            f"{_reason(exc)}",
        ) from exc
    try:
        conns: dict[int, Connection] = {c.id: c for c in reader.connections}
        topics = [
            Topic(c.id, c.topic, _normal_type(c.msgtype), c.msgcount) for c in reader.connections
        ]

        def messages(keys: set[int]) -> Iterator[tuple[int, int, Any]]:
            wanted = [conns[k] for k in sorted(keys)]
            _add_missing_types(reader.typestore, {c.msgtype for c in wanted}, profile, ros)
            for c in wanted:
                if c.msgtype not in reader.typestore.types:
                    raise _unknown_type(log.path, c.topic, c.msgtype, ros)
            try:
                for conn, log_ns, raw in reader.messages(connections=wanted):
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception as exc:
                        raise SourceError(
                            log.path,
                            f"topic {conn.topic}: the message at {log_ns} ns cannot be "
                            f"decoded as {conn.msgtype}: {_reason(exc)}",
                        ) from exc
                    yield conn.id, log_ns, msg
            except SourceError:
                raise
            except Exception as exc:
                raise SourceError(
                    log.path,
                    f"{_describe(log.kind)} is damaged or truncated: "
                    f"{type(exc).__name__}: {_reason(exc)}",
                ) from exc

        yield topics, messages
    finally:
        reader.close()


# --- plain MCAP files, through mcap ----------------------------------------------------------


def _check_mcap_frame(path: Path) -> None:
    """Clear errors for an empty, foreign or truncated file before the MCAP reader sees it."""
    size = path.stat().st_size
    if size == 0:
        raise SourceError(path, "the file is empty (0 bytes), so not an MCAP file")
    with path.open("rb") as f:
        head = f.read(len(MCAP_MAGIC))
        f.seek(max(size - len(MCAP_MAGIC), 0))
        tail = f.read()
    if head != MCAP_MAGIC:
        raise SourceError(path, "not an MCAP file: it does not start with the MCAP magic bytes")
    if tail != MCAP_MAGIC or size < 2 * len(MCAP_MAGIC) + 1:
        raise SourceError(
            path,
            "the MCAP file is truncated: it does not end with the MCAP magic bytes "
            "(was the recording cut short? `mcap recover` can salvage what it holds)",
        )


@dataclass(frozen=True)
class _McapIndex:
    schemas: dict[int, McapSchema]
    channels: dict[int, McapChannel]
    counts: dict[int, int] | None
    scanned: bool = False  # no usable summary: read the file front to back


def _mcap_index(reader: McapReader, f: IO[bytes]) -> _McapIndex:
    summary = reader.get_summary()
    if summary is not None and summary.channels:
        stats = summary.statistics
        counts = dict(stats.channel_message_counts) if stats is not None else None
        known = dict(summary.schemas)
        partial = any(c.schema_id and c.schema_id not in known for c in summary.channels.values())
        if partial:  # the summary may repeat the channels but not the schemas: in the data
            known.update(_data_schemas(f))
        # mcap's seeking reader looks schemas up in the summary: without them, read front
        # to back as for a file without a summary
        return _McapIndex(known, dict(summary.channels), counts, scanned=partial)
    # The summary is optional, and need not repeat the channels: scan the file once instead.
    schemas: dict[int, McapSchema] = {}
    channels: dict[int, McapChannel] = {}
    found: dict[int, int] = {}
    f.seek(0)
    for schema, ch, _message in NonSeekingReader(f, validate_crcs=True).iter_messages():
        channels[ch.id] = ch
        if schema is not None:
            schemas[schema.id] = schema
        found[ch.id] = found.get(ch.id, 0) + 1
    return _McapIndex(schemas, channels, found, scanned=True)


def _data_schemas(f: IO[bytes]) -> dict[int, McapSchema]:
    """Every schema record of the data section (inside chunks too), by id."""
    f.seek(0)
    found: dict[int, McapSchema] = {}
    for record in StreamReader(f, emit_chunks=False, validate_crcs=True).records:
        if isinstance(record, McapSchema):
            found.setdefault(record.id, record)
    return found


def _iter_mcap(
    reader: McapReader, f: IO[bytes], index: _McapIndex, topics: list[str]
) -> Iterator[tuple[Any, McapChannel, Any]]:
    f.seek(0)
    if index.scanned:
        return NonSeekingReader(f, validate_crcs=True).iter_messages(topics=topics)
    return reader.iter_messages(topics=topics)


class _McapDecoders:
    """Per-channel decoders: JSON, CDR (ros2msg, ros2idl schemas) and ROS 1 (ros1msg)."""

    def __init__(self, path: Path, index: _McapIndex, profile: Profile) -> None:
        self.path = path
        self.index = index
        self.profile = profile
        self.stores = {"ros1": get_typestore(Stores.EMPTY), "ros2": get_typestore(Stores.EMPTY)}

    def msgtype(self, ch: McapChannel) -> str:
        schema = self.index.schemas.get(ch.schema_id)
        return _normal_type(schema.name) if schema is not None else ""

    def topic(self, ch: McapChannel) -> Topic:
        counts = self.index.counts
        count = None if counts is None else counts.get(ch.id, 0)
        return Topic(ch.id, ch.topic, self.msgtype(ch), count, ch.message_encoding == "json")

    def decoder(self, ch: McapChannel) -> Callable[[bytes], Any]:
        encoding = ch.message_encoding
        if encoding == "json":
            return json.loads
        ros = {"cdr": "ros2", "ros1": "ros1"}.get(encoding)
        if ros is None:
            raise SourceError(
                self.path,
                f"topic {ch.topic}: message encoding {encoding!r} is not supported "
                "(terrainlog reads json, cdr and ros1)",
            )
        name = self.msgtype(ch)
        if not name:
            problem = (
                f"its schema (id {ch.schema_id}) is in neither the summary nor the data"
                if ch.schema_id
                else "its channel names no schema (id 0)"
            )
            raise SourceError(
                self.path,
                f"topic {ch.topic}: {encoding} messages without a schema cannot be decoded: "
                f"{problem}",
            )
        store = self.stores[ros]
        self._register(store, self.index.schemas[ch.schema_id], name, ch.topic)
        _add_missing_types(store, {name}, self.profile, ros)
        if name not in store.types:
            raise _unknown_type(self.path, ch.topic, name, ros)
        if ros == "ros1":
            return lambda data: store.deserialize_ros1(data, name)
        return lambda data: store.deserialize_cdr(data, name)

    def _register(self, store: Typestore, schema: McapSchema, name: str, topic: str) -> None:
        if name in store.types or not schema.data:
            return
        text = schema.data.decode(errors="replace")
        try:
            if schema.encoding == "ros2idl":
                types = get_types_from_idl(text)
            elif schema.encoding in ("ros2msg", "ros1msg"):
                types = get_types_from_msg(text, name)
            else:
                return
        except Exception as exc:
            raise SourceError(
                self.path,
                f"topic {topic}: the {schema.encoding} schema of {name} cannot be parsed: "
                f"{_reason(exc)}",
            ) from exc
        store.register({_normal_type(k): v for k, v in types.items() if k not in store.fielddefs})


@contextmanager
def _open_mcap(log: SourceLog, profile: Profile) -> Iterator[tuple[list[Topic], Messages]]:
    path = log.path
    _check_mcap_frame(path)
    with path.open("rb") as f:
        try:
            reader = make_reader(f, validate_crcs=True)
            index = _mcap_index(reader, f)
        except Exception as exc:
            raise SourceError(
                path, f"not a readable MCAP file (damaged?): {type(exc).__name__}: {_reason(exc)}"
            ) from exc
        decoders = _McapDecoders(path, index, profile)
        topics = [decoders.topic(ch) for ch in index.channels.values()]

        def messages(keys: set[int]) -> Iterator[tuple[int, int, Any]]:
            decode = {k: decoders.decoder(index.channels[k]) for k in sorted(keys)}
            wanted = sorted({index.channels[k].topic for k in keys})
            try:
                for _s, ch, message in _iter_mcap(reader, f, index, wanted):
                    if ch.id not in decode:
                        continue
                    try:
                        msg = decode[ch.id](message.data)
                    except Exception as exc:
                        raise SourceError(
                            path,
                            f"topic {ch.topic}: the message at {message.log_time} ns cannot be "
                            f"decoded ({ch.message_encoding}): {_reason(exc)}",
                        ) from exc
                    yield ch.id, message.log_time, msg
            except SourceError:
                raise
            except Exception as exc:
                raise SourceError(
                    path,
                    f"the MCAP file is damaged: {type(exc).__name__}: {_reason(exc)}",
                ) from exc

        yield topics, messages


# --- choosing topics, reading --------------------------------------------------------------


def _matches(spec: ChannelSpec, t: Topic) -> bool:
    """A topic feeds a channel when it matches the profile's topic and type, where given."""
    if spec.topic is None and spec.msgtype is None:
        return False
    if spec.topic is not None and t.topic != spec.topic:
        return False
    return spec.msgtype is None or t.msgtype == _normal_type(spec.msgtype)


def _select(
    profile: Profile, topics: list[Topic], log: SourceLog, result: ReadResult
) -> list[tuple[ChannelSpec, Topic, str | None]]:
    chosen = []
    for name, spec in profile.channels.items():
        hits = sorted(
            (t for t in topics if t.count != 0 and _matches(spec, t)), key=lambda t: t.topic
        )
        want = " of type ".join(x for x in (spec.topic, spec.msgtype) if x)
        if not hits:
            if spec.required:
                raise SourceError(
                    log.path,
                    f"the profile requires channel {name} from {want}, "
                    f"but no topic with messages matches; the log holds: "
                    f"{_listing(topics)}",
                )
            continue
        if len(hits) > 1 and spec.multiple == "error":
            raise SourceError(
                log.path,
                f"channel {name}: several topics match {want}: {', '.join(t.topic for t in hits)}",
            )
        if len(hits) > 1 and spec.multiple == "first":
            result.warnings.append(
                f"channel {name}: several topics match {want}; using "
                f"{hits[0].topic}, ignoring {', '.join(t.topic for t in hits[1:])}"
            )
            hits = hits[:1]
        if spec.multiple == "instances":
            chosen.extend(_instances(spec, hits, log, result))
        else:
            chosen.extend((spec, t, None) for t in hits)
    if not chosen:
        raise SourceError(
            log.path,
            f"no topic matches any channel of profile {profile.name}; "
            f"the log holds: {_listing(topics)}",
        )
    return chosen


def _instances(
    spec: ChannelSpec, hits: list[Topic], log: SourceLog, result: ReadResult
) -> list[tuple[ChannelSpec, Topic, str | None]]:
    """One instance per topic, named by the profile's instance pattern or else by the topic."""
    out: list[tuple[ChannelSpec, Topic, str | None]] = []
    for t in hits:
        if spec.instance is None:
            out.append((spec, t, _instance(t.topic)))
            continue
        m = spec.instance.search(t.topic)
        if m is None or not m["name"]:
            result.warnings.append(
                f"channel {spec.name}: topic {t.topic} does not match the instance pattern "
                f"{spec.instance.pattern!r}; skipped"
            )
            continue
        out.append((spec, t, _instance(m["name"])))
    names: dict[str | None, str] = {}
    for _spec, t, name in out:
        if name in names:
            raise SourceError(
                log.path,
                f"channel {spec.name}: topics {names[name]} and {t.topic} both make instance "
                f"{name}; give the channel an instance pattern that tells them apart",
            )
        names[name] = t.topic
    return out


def _listing(topics: list[Topic]) -> str:
    def count(t: Topic) -> str:
        return "? messages" if t.count is None else f"{t.count} messages"

    return ", ".join(f"{t.topic} ({t.msgtype or 'no schema'}, {count(t)})" for t in topics) or (
        "no topics"
    )


def _check_counts(
    log: SourceLog, extractors: dict[int, list[_Extractor]], read: dict[int, int]
) -> None:
    """A log whose index promises more messages than could be read lost some: refuse it."""
    for key, exs in extractors.items():
        expected, got = exs[0].topic.count, read.get(key, 0)
        if expected is not None and got < expected:
            raise SourceError(
                log.path,
                f"{_describe(log.kind)} is truncated or damaged: topic {exs[0].topic.topic} holds "
                f"{expected} messages by its index, but only {got} could be read",
            )


def _builder(ex: _Extractor, key: int, index: int, spill_dir: Path) -> SeriesBuilder:
    units = [canonical(ex.spec.name).unit_of(f) or "" for f in ex.fields]
    scale, offset = ex.scale_offset()
    return SeriesBuilder(
        ex.spec.name,
        ex.fields,
        units,
        ex.topic.topic,
        spill_dir / f"{key}-{index}.f64",
        categorical=ex.categorical,
        scale=None if (scale == 1).all() or ex.categorical else scale,
        offset=None if (offset == 0).all() else offset,
    )


def read_bag_log(log: SourceLog, profile: Profile, spill_dir: Path) -> ReadResult:
    """Stream one bag or MCAP file into raw channel series; one topic may feed several
    channels (JointState: joints, and wheels from the wheel joints)."""
    result = ReadResult()
    opener = _open_mcap(log, profile) if log.kind == "mcap" else _open_rosbags(log, profile)
    read: dict[int, int] = {}
    with opener as (topics, messages):
        chosen = _select(profile, topics, log, result)
        extractors: dict[int, list[_Extractor]] = {}
        for spec, t, inst in chosen:
            extractors.setdefault(t.key, []).append(_Extractor(spec, t, inst, profile))
        builders: dict[tuple[int, int], SeriesBuilder | None] = {}
        use_header = profile.stamp == "header"
        for key, log_ns, msg in messages(set(extractors)):
            stamp = _stamp_ns(msg, log_ns) if use_header else log_ns
            for i, ex in enumerate(extractors[key]):
                if (key, i) not in builders:
                    ex.start(msg, log.path)
                    builders[key, i] = _builder(ex, key, i, spill_dir) if ex.fields else None
                builder = builders[key, i]
                if builder is not None:
                    builder.append(stamp, ex.row(msg, log.path))
            read[key] = read.get(key, 0) + 1
    _check_counts(log, extractors, read)
    for (key, i), builder in builders.items():
        ex = extractors[key][i]
        if ex.dropped:
            result.warnings.append(
                f"channel {ex.spec.name}: topic {ex.topic.topic} marks {', '.join(ex.dropped)} "
                "unknown; left out"
            )
        if builder is None:
            continue
        builder.labels = list(ex.labels)
        series = builder.finish()
        result.origins.setdefault(series.channel, []).append(ex.topic.topic)
        result.series.append(_with_enu(series) if profile.channels[series.channel].enu else series)
    found = {s.channel for s in result.series}
    missing = [n for n, s in profile.channels.items() if s.required and n not in found]
    if missing:
        raise SourceError(
            log.path, f"the profile requires channel {missing[0]}, but its topic holds no messages"
        )
    return result


def _with_enu(series: RawSeries) -> RawSeries:
    """Add local east/north/up (m) relative to the first fix, from latitude/longitude/altitude."""
    col = {f: i for i, f in enumerate(series.fields)}
    values = np.asarray(series.values)
    lat = np.radians(values[:, col["latitude"]])
    lon = np.radians(values[:, col["longitude"]])
    alt = values[:, col["altitude"]]
    a, e2 = 6378137.0, 6.69437999014e-3  # WGS 84

    def ecef(la: Any, lo: Any, h: Any) -> tuple[Any, Any, Any]:
        n = a / np.sqrt(1 - e2 * np.sin(la) ** 2)
        return (
            (n + h) * np.cos(la) * np.cos(lo),
            (n + h) * np.cos(la) * np.sin(lo),
            (n * (1 - e2) + h) * np.sin(la),
        )

    ok = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt))
    enu = np.full((len(values), 3), np.nan)
    if ok.size:
        i0 = ok[0]
        x, y, z = ecef(lat, lon, alt)
        dx, dy, dz = x - x[i0], y - y[i0], z - z[i0]
        sl, cl, so, co = np.sin(lat[i0]), np.cos(lat[i0]), np.sin(lon[i0]), np.cos(lon[i0])
        enu[:, 0] = -so * dx + co * dy
        enu[:, 1] = -sl * co * dx - sl * so * dy + cl * dz
        enu[:, 2] = cl * co * dx + cl * so * dy + sl * dz
    return RawSeries(
        series.channel,
        [*series.fields, "east", "north", "up"],
        [*series.units, "m", "m", "m"],
        series.t_ns,
        np.column_stack([values, enu]),
        series.origin,
    )
