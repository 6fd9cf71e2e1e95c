"""Bags and MCAP files: ROS 1 .bag, rosbag2 folders (sqlite3 or mcap storage, split or not),
and plain MCAP files with CDR (ros2msg schemas) or JSON (jsonschema) messages.

Messages stream through: only the rows of the mapped channels are kept, and those spill to
disk past a limit, so memory stays bounded whatever the size of the bag.
"""

from __future__ import annotations

import json
import math
import operator
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from terrainlog.channels import channel as canonical
from terrainlog.errors import SourceError
from terrainlog.ingest.readers.base import ReadResult
from terrainlog.ingest.series import RawSeries, SeriesBuilder
from terrainlog.ingest.sources import SourceLog
from terrainlog.profiles import ChannelSpec, FieldSpec, Profile

__all__ = ["read_bag_log"]

DEFAULT_STORE = Stores.ROS2_HUMBLE


@dataclass(frozen=True)
class Topic:
    key: int
    topic: str
    msgtype: str
    count: int


Getter = Callable[[Any], Any]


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


class _Extractor:
    """Turns the messages of one topic into rows of one channel."""

    def __init__(
        self, spec: ChannelSpec, topic: Topic, instance: str | None, is_json: bool, path: Path
    ) -> None:
        self.spec = spec
        self.topic = topic
        self.path = path
        self.is_json = is_json
        self.fields: list[str] = []
        self._getters: list[Getter] = []
        self._factors: list[tuple[float, float]] = []
        self._names_of: Getter | None = None
        self._by_name: list[tuple[str, FieldSpec, Getter]] = []
        self._index_cache: dict[tuple[str, ...], list[int]] = {}
        for f in spec.fields:
            self.fields.append(f.name.replace("{name}", instance or ""))
            self._getters.append(_getter(f.source, is_json))
            self._factors.append((f.factor, f.offset))

    def start(self, msg: Any) -> None:
        """Fix the field list from the first message (JointState names its joints there)."""
        by_name = self.spec.by_name
        if by_name is None:
            return
        self._names_of = _getter(by_name.names, self.is_json)
        names = [str(n) for n in self._names_of(msg)]
        for name in names:
            for f in by_name.fields:
                getter = _getter(f.source, self.is_json)
                if len(getter(msg)) == len(names):  # an empty array means "not published"
                    self.fields.append(f"{name}.{f.name}")
                    self._by_name.append((name, f, getter))

    def row(self, msg: Any) -> list[float]:
        try:
            out = [
                float(g(msg)) * a + b
                for g, (a, b) in zip(self._getters, self._factors, strict=True)
            ]
        except (AttributeError, KeyError, IndexError, TypeError) as exc:
            raise SourceError(
                self.path,
                f"topic {self.topic.topic} ({self.topic.msgtype}) has no field the profile's "
                f"channel {self.spec.name} reads: {exc}",
            ) from exc
        if self._names_of is not None:
            names = tuple(str(n) for n in self._names_of(msg))
            index = self._index_cache.get(names)
            if index is None:
                where = {n: i for i, n in enumerate(names)}
                index = [where.get(name, -1) for name, _, _ in self._by_name]
                self._index_cache[names] = index
            for (_, f, getter), i in zip(self._by_name, index, strict=True):
                array = getter(msg)
                out.append(
                    float(array[i]) * f.factor + f.offset if 0 <= i < len(array) else math.nan
                )
        return out


def _stamp_ns(msg: Any, log_ns: int, is_json: bool) -> int:
    header = msg.get("header") if isinstance(msg, dict) else getattr(msg, "header", None)
    if header is None:
        return log_ns
    stamp = header.get("stamp") if is_json else getattr(header, "stamp", None)
    if stamp is None:
        return log_ns
    if is_json:
        ns = int(stamp.get("sec", 0)) * 1_000_000_000 + int(
            stamp.get("nanosec", stamp.get("nsec", 0))
        )
    else:
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns if ns > 0 else log_ns


def _add_missing_types(reader: AnyReader, needed: set[str], profile: Profile) -> None:
    """Types a bag does not define come from the profile, then from the default typestore."""
    store = reader.typestore
    for name, text in profile.types.items():
        if name in needed and name not in store.types:
            store.register(get_types_from_msg(text, name))
    if needed - set(store.types):
        default = get_typestore(DEFAULT_STORE)
        store.register({k: v for k, v in default.fielddefs.items() if k not in store.fielddefs})


@contextmanager
def _open_rosbags(
    log: SourceLog, profile: Profile
) -> Iterator[tuple[list[Topic], Callable[[set[int]], Iterator[tuple[int, int, Any]]], set[str]]]:
    try:
        reader = AnyReader([log.path], default_typestore=get_typestore(DEFAULT_STORE))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError, IndexError) as exc:
        raise SourceError(log.path, f"cannot open as {_describe(log.kind)}: {exc}") from exc
    try:
        conns: dict[int, Connection] = {c.id: c for c in reader.connections}
        topics = [Topic(c.id, c.topic, c.msgtype, c.msgcount) for c in reader.connections]

        def messages(keys: set[int]) -> Iterator[tuple[int, int, Any]]:
            wanted = [conns[k] for k in sorted(keys)]
            _add_missing_types(reader, {c.msgtype for c in wanted}, profile)
            for c in wanted:
                if c.msgtype not in reader.typestore.types:
                    raise SourceError(
                        log.path,
                        f"topic {c.topic} has message type {c.msgtype}, which the bag does not "
                        "define and neither the profile's types nor the ROS 2 typestore knows; "
                        "add its definition under types: in the profile",
                    )
            try:
                for conn, log_ns, raw in reader.messages(connections=wanted):
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception as exc:
                        raise SourceError(
                            log.path,
                            f"topic {conn.topic}: message at {log_ns} ns cannot be "
                            f"decoded as {conn.msgtype}: {exc}",
                        ) from exc
                    yield conn.id, log_ns, msg
            except SourceError:
                raise
            except Exception as exc:
                raise SourceError(
                    log.path,
                    f"{_describe(log.kind)} is damaged or truncated: {type(exc).__name__}: {exc}",
                ) from exc

        yield topics, messages, set(reader.typestore.types)
    finally:
        reader.close()


@contextmanager
def _open_json_mcap(
    log: SourceLog,
) -> Iterator[tuple[list[Topic], Callable[[set[int]], Iterator[tuple[int, int, Any]]], set[str]]]:
    with log.path.open("rb") as f:
        try:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
        except (McapError, OSError, ValueError) as exc:
            raise SourceError(log.path, f"not a readable MCAP file: {exc}") from exc
        if summary is None:
            raise SourceError(log.path, "MCAP file has no summary (was it closed properly?)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        topics = []
        for cid, ch in summary.channels.items():
            if ch.message_encoding != "json":
                continue
            schema = summary.schemas.get(ch.schema_id)
            topics.append(Topic(cid, ch.topic, schema.name if schema else "", counts.get(cid, 0)))

        def messages(keys: set[int]) -> Iterator[tuple[int, int, Any]]:
            wanted = [summary.channels[k].topic for k in keys]
            try:
                for _s, ch, message in reader.iter_messages(topics=wanted):
                    try:
                        decoded = json.loads(message.data)
                    except ValueError as exc:
                        raise SourceError(
                            log.path, f"topic {ch.topic}: a message is not valid JSON: {exc}"
                        ) from exc
                    yield ch.id, message.log_time, decoded
            except (McapError, EOFError) as exc:
                raise SourceError(log.path, f"MCAP file is damaged: {exc}") from exc

        yield topics, messages, {t.msgtype for t in topics}


def _json_mcap(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, EOFError) as exc:
        raise SourceError(path, f"not a readable MCAP file: {exc}") from exc
    if summary is None:
        raise SourceError(path, "MCAP file has no summary (was it closed properly?)")
    return any(ch.message_encoding == "json" for ch in summary.channels.values())


def _describe(kind: str) -> str:
    return {"ros1": "a ROS 1 bag", "rosbag2": "a rosbag2 bag", "mcap": "an MCAP file"}.get(
        kind, kind
    )


def _select(
    profile: Profile, topics: list[Topic], log: SourceLog, result: ReadResult
) -> list[tuple[ChannelSpec, Topic, str | None]]:
    chosen = []
    for name, spec in profile.channels.items():
        hits = sorted(
            (
                t
                for t in topics
                if t.count != 0
                and (
                    (spec.topic is not None and t.topic == spec.topic)
                    or (spec.msgtype is not None and t.msgtype == spec.msgtype)
                )
            ),
            key=lambda t: t.topic,
        )
        want = spec.topic or spec.msgtype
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
        for t in hits:
            chosen.append((spec, t, _instance(t.topic) if spec.multiple == "instances" else None))
    if not chosen:
        raise SourceError(
            log.path,
            f"no topic matches any channel of profile {profile.name}; "
            f"the log holds: {_listing(topics)}",
        )
    return chosen


def _listing(topics: list[Topic]) -> str:
    return ", ".join(f"{t.topic} ({t.msgtype}, {t.count} messages)" for t in topics) or "nothing"


def read_bag_log(log: SourceLog, profile: Profile, spill_dir: Path) -> ReadResult:
    """Stream one bag or MCAP file into raw channel series."""
    result = ReadResult()
    is_json = log.kind == "mcap" and _json_mcap(log.path)
    opener = _open_json_mcap(log) if is_json else _open_rosbags(log, profile)
    with opener as (topics, messages, _types):
        chosen = _select(profile, topics, log, result)
        extractors = {
            t.key: _Extractor(spec, t, inst, is_json, log.path) for spec, t, inst in chosen
        }
        builders: dict[int, SeriesBuilder] = {}
        use_header = profile.stamp == "header"
        for key, log_ns, msg in messages(set(extractors)):
            ex = extractors[key]
            builder = builders.get(key)
            if builder is None:
                ex.start(msg)
                units = [canonical(ex.spec.name).unit_of(f) or "" for f in ex.fields]
                builder = builders[key] = SeriesBuilder(
                    ex.spec.name, ex.fields, units, ex.topic.topic, spill_dir / f"{key}.f64"
                )
            stamp = _stamp_ns(msg, log_ns, is_json) if use_header else log_ns
            builder.append(stamp, ex.row(msg))
    for key, builder in builders.items():
        series = builder.finish()
        result.origins.setdefault(series.channel, []).append(extractors[key].topic.topic)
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
