"""`terrainlog export foxglove`: one stored log as an MCAP file that Foxglove shows well.

The store's normalised files hold a second of samples per message (`SampleBlock`: arrays),
which Foxglove's Plot panel cannot draw. The export writes a separate file, leaving the
stored object (and its sha256) as it is, with:

- `/terrainlog/<channel>`: one message per clock sample for every channel of the log, of a
  type generated from the channel's fields (`terrainlog_viewer/msg/<Channel>Sample`): a
  `std_msgs/Header` (stamp = the sample's time), `bool valid`, then one `float64` per field,
  nested by the dots of the canonical field names, so `wrench` field `lf.force.z` is the
  message path `/terrainlog/wrench.lf.force.z` (names Foxglove or ROS 2 would refuse are
  made lower-case identifiers; the metadata record `terrainlog.export` maps every field to
  its path). Invalid samples carry `valid: false` and NaN. `source_label` carries the label
  itself (`string terrain`, empty where unlabelled) and its `int32 code`.
- `/terrainlog/gnss/fix`: `sensor_msgs/msg/NavSatFix` at every valid DGPS sample (Map panel).
- `/terrainlog/segments`: `rcl_interfaces/msg/Log`, one per segment at its start (Log panel:
  kind/member as the node name, label, purity, length and id as the text), and
  `/terrainlog/segments/detail`: `terrainlog_msgs/msg/Segment`, as in the stored file.

Every schema is ros2msg text in the layout rosbag2 writes (the type, then each dependency
after a `MSG:` line), every message CDR, so rosbags and mcap's readers decode them as well.

Times: the log's clock where the source had an absolute one (bag header stamps, epoch or ISO
times in CSV files). A source with relative times only (BorealTC's CSV files start at t = 0)
has none; its samples keep their seconds since the start, which Foxglove shows as
1970-01-01T00:00:00Z plus the elapsed time, unless a start is given (`start_ns`, `--start`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from terrainlog import __version__
from terrainlog.channels import SEGMENT_TYPE, schema_text
from terrainlog.errors import TerrainlogError
from terrainlog.normalized.blocks import SegmentEncoder
from terrainlog.normalized.reader import NormalizedLog
from terrainlog.normalized.writer import BatchWriter
from terrainlog.simulate.cdr import Encoder

__all__ = [
    "ABSOLUTE_AFTER_NS",
    "EXPORT_VERSION",
    "META_EXPORT",
    "ExportResult",
    "export_foxglove",
    "ros2msg_text",
    "write_foxglove",
]

EXPORT_VERSION = "1"
META_EXPORT = "terrainlog.export"
PACKAGE = "terrainlog_viewer"
TOPIC = "/terrainlog/"
SEGMENTS_TOPIC = "/terrainlog/segments"
SEGMENT_DETAIL_TOPIC = "/terrainlog/segments/detail"
FIX_TOPIC = "/terrainlog/gnss/fix"
ABSOLUTE_AFTER_NS = 946_684_800 * 10**9  # 2000-01-01: an earlier clock counts from the start
SPAN_SAMPLES = 4096  # clock samples read and written at a time: bounded memory on long logs
LOG_TYPE = "rcl_interfaces/msg/Log"
FIX_TYPE = "sensor_msgs/msg/NavSatFix"
LOG_INFO = 20
_STAMP = [("header.stamp.sec", "int32"), ("header.stamp.nanosec", "uint32")]


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote."""

    path: Path
    log_id: str
    name: str
    samples: int
    clock: str  # source | relative | given
    start_ns: int  # the time of the first sample in the file
    messages: dict[str, int] = field(default_factory=dict)  # per topic
    fields: dict[str, dict[str, str]] = field(default_factory=dict)  # channel: field -> path

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())


# --- message definitions -------------------------------------------------------------------


def _short(msgtype: str) -> str:
    """pkg/msg/Type -> pkg/Type, as ROS 2 message definitions spell a field's type."""
    return msgtype.replace("/msg/", "/")


def _field_line(store: Typestore, name: str, node: Any, spec: Any) -> tuple[str, list[str]]:
    """One line of a .msg definition and the message types it depends on."""
    if node == Nodetype.NAME:
        return f"{_short(spec)} {name}", [spec]
    if node == Nodetype.BASE:
        typ, bound = spec
        return f"{typ}{f'<={bound}' if bound else ''} {name}", []
    (inner_node, inner), count = spec
    suffix = f"[{count}]" if node == Nodetype.ARRAY else (f"[<={count}]" if count else "[]")
    if inner_node == Nodetype.NAME:
        return f"{_short(inner)}{suffix} {name}", [inner]
    return f"{inner[0]}{suffix} {name}", []


def ros2msg_text(store: Typestore, msgtype: str) -> str:
    """The ros2msg schema text of `msgtype` with every dependency, in rosbag2's layout."""
    out: list[str] = []
    done: set[str] = set()
    todo = [msgtype]
    while todo:
        name = todo.pop(0)
        if name in done:
            continue
        done.add(name)
        consts, fields = store.fielddefs[name]
        lines = [f"{typ} {cname}={value}" for cname, typ, value in consts]
        for fname, (node, spec) in fields:
            line, deps = _field_line(store, fname, node, spec)
            lines.append(line)
            todo.extend(d for d in deps if d not in done)
        text = "\n".join(lines) + "\n"
        out.append(text if name == msgtype else f"{'=' * 80}\nMSG: {_short(name)}\n{text}")
    return "".join(out)


def _ident(part: str) -> str:
    """A field name Foxglove and ROS 2 accept: lower case letters, digits, single _."""
    text = re.sub(r"_+", "_", re.sub(r"[^a-z0-9_]", "_", part.lower())).strip("_")
    return text if text[:1].isalpha() else f"f_{text}".rstrip("_")


def _camel(text: str) -> str:
    return "".join(p[:1].upper() + p[1:] for p in re.split(r"[^A-Za-z0-9]+", text) if p)


class _ChannelType:
    """The per-sample message type of one channel: nested by the dots of its field names."""

    def __init__(self, store: Typestore, channel: str, fields: Sequence[str]) -> None:
        self.channel = channel
        self.msgtype = f"{PACKAGE}/msg/{_camel(channel)}Sample"
        root: dict[str, Any] = {"header": None, "valid": None}
        self.paths: list[str] = []
        for index, name in enumerate(fields):
            parts = [_ident(p) for p in name.split(".")]
            if not self._place(root, parts, index):
                flat = "_".join(parts)
                while flat in root:
                    flat += "_x"
                root[flat] = index
                parts = [flat]
            self.paths.append(".".join(parts))
        self.types: dict[str, str] = {}
        self._define(root, self.msgtype, root=True)
        for name, text in self.types.items():
            store.register(get_types_from_msg(text, name))
        varying = [*_STAMP, ("valid", "bool"), *((p, "float64") for p in self.paths)]
        self.encoder = Encoder(store, self.msgtype, {"header.frame_id": "base_link"}, varying)

    @staticmethod
    def _place(root: dict[str, Any], parts: list[str], index: int) -> bool:
        node = root
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                return False
            node = child
        if parts[-1] in node:
            return False
        node[parts[-1]] = index
        return True

    def _define(self, node: dict[str, Any], msgtype: str, *, root: bool = False) -> None:
        lines = ["std_msgs/Header header", "bool valid"] if root else []
        for name, child in node.items():
            if root and name in ("header", "valid"):
                continue
            if isinstance(child, dict):
                sub = f"{msgtype}{_camel(name)}"
                while sub in self.types:
                    sub += "X"
                self._define(child, sub)
                lines.append(f"{_short(sub)} {name}")
            else:
                lines.append(f"float64 {name}")
        self.types[msgtype] = "\n".join(lines) + "\n"

    def encode(
        self, stamps: npt.NDArray[np.int64], values: npt.NDArray[np.float64], valid: Any
    ) -> list[bytes]:
        columns: dict[str, Any] = {
            "header.stamp.sec": stamps // 1_000_000_000,
            "header.stamp.nanosec": stamps % 1_000_000_000,
            "valid": np.asarray(valid, dtype=np.uint8),
            **{path: values[i] for i, path in enumerate(self.paths)},
        }
        return _split(self.encoder.encode(columns, len(stamps)), self.encoder.size)


LABEL_TYPE = f"{PACKAGE}/msg/SourceLabelSample"
LABEL_MSG = "std_msgs/Header header\nbool valid\nint32 code\nstring terrain\n"


class _LabelType:
    """source_label per sample: the label's text beside its code (one layout per label)."""

    def __init__(self, store: Typestore, names: Sequence[str]) -> None:
        store.register(get_types_from_msg(LABEL_MSG, LABEL_TYPE))
        self.store = store
        self.msgtype = LABEL_TYPE
        self.names = list(names)
        self._encoders: dict[int, Encoder] = {}
        self.paths = ["code"]

    def _encoder(self, code: int) -> Encoder:
        if code not in self._encoders:
            text = self.names[code] if 0 <= code < len(self.names) else ""
            varying = [*_STAMP, ("valid", "bool"), ("code", "int32")]
            fixed = {"header.frame_id": "base_link", "terrain": text}
            self._encoders[code] = Encoder(self.store, LABEL_TYPE, fixed, varying)
        return self._encoders[code]

    def encode(
        self, stamps: npt.NDArray[np.int64], values: npt.NDArray[np.float64], valid: Any
    ) -> list[bytes]:
        codes = np.where(np.isfinite(values[0]), values[0], -1).astype(np.int64)
        out: list[bytes] = [b""] * len(stamps)
        for code in np.unique(codes).tolist():
            at = np.flatnonzero(codes == code)
            encoder = self._encoder(int(code))
            columns: dict[str, Any] = {
                "header.stamp.sec": stamps[at] // 1_000_000_000,
                "header.stamp.nanosec": stamps[at] % 1_000_000_000,
                "valid": np.asarray(valid, dtype=np.uint8)[at],
                "code": codes[at],
            }
            for i, data in zip(
                at.tolist(), _split(encoder.encode(columns, len(at)), encoder.size), strict=True
            ):
                out[i] = data
        return out


def _split(raw: npt.NDArray[np.uint8], size: int) -> list[bytes]:
    data = raw.tobytes()
    return [data[k : k + size] for k in range(0, len(data), size)]


# --- writing --------------------------------------------------------------------------------


class _Out:
    """The export's MCAP writer: schemas, channels and message counts per topic."""

    def __init__(self, writer: BatchWriter, store: Typestore) -> None:
        self.writer = writer
        self.store = store
        self.counts: dict[str, int] = {}
        self._ids: dict[str, int] = {}

    def channel(self, topic: str, msgtype: str, text: str | None = None, **meta: str) -> int:
        schema = self.writer.register_schema(
            name=msgtype,
            encoding="ros2msg",
            data=(text or ros2msg_text(self.store, msgtype)).encode(),
        )
        self._ids[topic] = self.writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema, metadata=meta
        )
        self.counts[topic] = 0
        return self._ids[topic]

    def add(self, topic: str, stamps: Sequence[int], datas: Sequence[bytes]) -> None:
        self.writer.add_messages(self._ids[topic], stamps, datas)
        self.counts[topic] += len(datas)


def _segment_texts(
    row: Mapping[str, Any], current: Mapping[str, tuple[str, str]], rate_hz: float
) -> tuple[str, str]:
    """The Log message's node name and text for one segment."""
    member = row.get("member") or "-"
    name = f"{row['kind']}/{member}"
    seconds = (row["end_index"] - row["start_index"]) / rate_hz
    label = row.get("label")
    purity = row.get("purity")
    parts = [f"{row['kind']} {member}", f"{seconds:.2f} s"]
    if label:
        parts.append(f"source label {label} (purity {purity:.2f})")
    else:
        parts.append("no source label")
    now = current.get(row["segment_id"])
    if now is not None:
        parts.append(f"current label {now[0]} ({now[1]})")
    parts.append(f"id {row['segment_id']}")
    return name, ", ".join(parts)


def _segment_detail(encoder: SegmentEncoder, row: Mapping[str, Any], shift: int) -> bytes:
    nan = float("nan")
    return encoder.encode(
        segment_id=row["segment_id"],
        kind=row["kind"],
        member=row.get("member") or "",
        label=row.get("label") or "",
        params=row.get("params") or "",
        numbers=(
            row["start_index"],
            row["end_index"],
            row["start_ns"] + shift,
            row["end_ns"] + shift,
            nan if row.get("start_m") is None else row["start_m"],
            nan if row.get("end_m") is None else row["end_m"],
        ),
        purity=nan if row.get("purity") is None else row["purity"],
    )


def write_foxglove(
    log: NormalizedLog,
    out: Path,
    *,
    segments: Sequence[Mapping[str, Any]] = (),
    current: Mapping[str, tuple[str, str]] | None = None,
    start_ns: int | None = None,
    channels: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Write `log` as a Foxglove-friendly MCAP file at `out` (see the module docstring).

    `segments`: rows of the segments table (or the stored file's segments); `current`: the
    current label and origin per segment id, named in the Log text; `start_ns`: the wall
    clock of the first sample, for a log whose source had none (or to move it); `channels`:
    a subset of the log's channels.
    """
    meta = log.metadata.get("terrainlog", {})
    label_names = json.loads(meta.get("label_names") or "{}")
    wanted = list(log.channels) if channels is None else list(channels)
    unknown = [c for c in wanted if c not in log.channels]
    if unknown:
        raise TerrainlogError(
            f"{log.path}: log has no channel {unknown[0]}; it has {', '.join(log.channels)}"
        )
    clock_start = log.clock_start_ns
    if start_ns is not None:
        shift, clock = start_ns - clock_start, "given"
    else:
        shift, clock = 0, "source" if clock_start >= ABSOLUTE_AFTER_NS else "relative"
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, _ChannelType | _LabelType] = {}
    for name in wanted:
        info = log.channels[name]
        if name == "source_label":
            types[name] = _LabelType(store, label_names.get(name) or [])
        else:
            types[name] = _ChannelType(store, name, info.fields)
    fields = {n: dict(zip(log.channels[n].fields, t.paths, strict=True)) for n, t in types.items()}
    rows = sorted(segments, key=lambda r: (r["start_ns"], r["kind"], r.get("member") or ""))
    current = current or {}
    gnss = "gnss" in wanted and {"latitude", "longitude", "altitude"} <= set(
        log.channels["gnss"].fields
    )
    tmp = out.with_name(f".{out.name}.part")
    try:
        with tmp.open("wb") as f:
            writer = BatchWriter(f, compression=CompressionType.ZSTD, chunk_size=1 << 20)
            writer.start(profile="ros2", library=f"terrainlog {__version__} export foxglove")
            sink = _Out(writer, store)
            for name, typ in types.items():
                info = log.channels[name]
                sink.channel(
                    f"{TOPIC}{name}",
                    typ.msgtype,
                    channel=name,
                    units=json.dumps(dict(zip(info.fields, info.units, strict=True))),
                    paths=json.dumps(fields[name]),
                )
            if gnss:
                sink.channel(FIX_TOPIC, FIX_TYPE)
            if rows:
                sink.channel(SEGMENTS_TOPIC, LOG_TYPE)
                sink.channel(SEGMENT_DETAIL_TOPIC, SEGMENT_TYPE, schema_text(SEGMENT_TYPE))
            _write_samples(
                log,
                sink,
                types,
                shift=shift,
                gnss=gnss,
                rows=rows,
                current=current,
                progress=progress,
            )
            writer.add_metadata(
                name=META_EXPORT,
                data={
                    "format": EXPORT_VERSION,
                    "log_id": meta.get("log_id", ""),
                    "name": meta.get("name", ""),
                    "clock": clock,
                    "shift_ns": str(shift),
                    "start_ns": str(clock_start + shift),
                    "fields": json.dumps(fields),
                    "terrainlog_version": __version__,
                },
            )
            for key, record in log.metadata.items():
                writer.add_metadata(name=key, data=dict(record))
            writer.finish()  # type: ignore[no-untyped-call]
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ExportResult(
        path=out,
        log_id=meta.get("log_id", ""),
        name=meta.get("name", ""),
        samples=log.sample_count,
        clock=clock,
        start_ns=clock_start + shift,
        messages=dict(sink.counts),
        fields=fields,
    )


def _write_samples(
    log: NormalizedLog,
    sink: _Out,
    types: Mapping[str, _ChannelType | _LabelType],
    *,
    shift: int,
    gnss: bool,
    rows: Sequence[Mapping[str, Any]],
    current: Mapping[str, tuple[str, str]],
    progress: Callable[[int, int], None] | None,
) -> None:
    """Every channel span by span, in time order, with the segments that start in each."""
    n = log.sample_count
    fix = _fix_encoder(sink.store) if gnss else None
    detail = SegmentEncoder()
    log_cls = sink.store.types[LOG_TYPE]
    time_cls = sink.store.types["builtin_interfaces/msg/Time"]
    k = 0
    for first in range(0, n, SPAN_SAMPLES):
        stop = min(n, first + SPAN_SAMPLES)
        data = log.read_many(dict.fromkeys(types), first, stop)
        stamps = log.times_ns(first, stop) + shift
        end = int(stamps[-1]) + 1 if stop < n else None
        for name, typ in types.items():
            samples = data[name]
            sink.add(
                f"{TOPIC}{name}", stamps.tolist(), typ.encode(stamps, samples.values, samples.valid)
            )
        if fix is not None:
            _add_fixes(sink, fix, log.channels["gnss"].fields, data["gnss"], stamps)
        part = []
        while k < len(rows) and (end is None or rows[k]["start_ns"] + shift < end):
            part.append(rows[k])
            k += 1
        if part:
            times = [int(r["start_ns"]) + shift for r in part]
            logs = []
            for row, t in zip(part, times, strict=True):
                name, text = _segment_texts(row, current, log.rate_hz)
                msg = log_cls(
                    stamp=time_cls(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000),
                    level=LOG_INFO,
                    name=name,
                    msg=text,
                    file="",
                    function="",
                    line=0,
                )
                logs.append(bytes(sink.store.serialize_cdr(msg, LOG_TYPE)))
            sink.add(SEGMENTS_TOPIC, times, logs)
            sink.add(SEGMENT_DETAIL_TOPIC, times, [_segment_detail(detail, r, shift) for r in part])
        if progress is not None:
            progress(stop, n)


def _fix_encoder(store: Typestore) -> Encoder:
    varying = [*_STAMP, ("latitude", "float64"), ("longitude", "float64"), ("altitude", "float64")]
    fixed = {
        "header.frame_id": "gnss_link",
        "status.status": 0,  # STATUS_FIX
        "status.service": 1,  # SERVICE_GPS
        "position_covariance_type": 0,  # COVARIANCE_TYPE_UNKNOWN
    }
    return Encoder(store, FIX_TYPE, fixed, varying)


def _add_fixes(
    sink: _Out, encoder: Encoder, fields: list[str], samples: Any, stamps: npt.NDArray[np.int64]
) -> None:
    col = {f: i for i, f in enumerate(samples.fields)}
    at = np.flatnonzero(samples.valid)
    if not at.size:
        return
    t = stamps[at]
    columns = {
        "header.stamp.sec": t // 1_000_000_000,
        "header.stamp.nanosec": t % 1_000_000_000,
        **{f: samples.values[col[f]][at] for f in ("latitude", "longitude", "altitude")},
    }
    sink.add(FIX_TOPIC, t.tolist(), _split(encoder.encode(columns, len(at)), encoder.size))


# --- from a store ---------------------------------------------------------------------------


def export_foxglove(
    store: Any,
    row: Mapping[str, Any],
    out: Path,
    *,
    start_ns: int | None = None,
    channels: Sequence[str] | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Export the stored log of logs-table row `row` with its segments and their current
    labels (`latest` rule) to `out`."""
    from terrainlog.labels.current import resolve
    from terrainlog.labels.events import read_events

    has = list(row.get("channels") or ())
    unknown = [c for c in channels or () if c not in has]
    if unknown:  # named as the user named the log, not by its stored object's path
        raise TerrainlogError(
            f"log {row['name']}: no channel {unknown[0]}; it has {', '.join(has) or 'none'}"
        )
    if out.exists() and not overwrite:
        raise TerrainlogError(f"{out}: exists already; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise TerrainlogError(f"{out}: no such folder {out.parent}")
    segments = store.segments_table().to_pylist()
    mine = [s for s in segments if s["log_id"] == row["log_id"]]
    ids = {s["segment_id"] for s in mine}
    labels = resolve(read_events(store)).select(["segment_id", "label", "origin"]).to_pylist()
    current = {r["segment_id"]: (r["label"], r["origin"]) for r in labels if r["segment_id"] in ids}
    with store.open_log(row) as log:
        return write_foxglove(
            log,
            out,
            segments=mine,
            current=current,
            start_ns=start_ns,
            channels=channels,
            progress=progress,
        )
