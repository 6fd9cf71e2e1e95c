"""Real robot logs for the bag reader tests, written with rosbags' and mcap's own writers.

Every topic carries known analytic functions of time, so a test can compare what comes out of
the normalised log with the truth. `STREAMS` lists the topics; `Stream.values(t)` gives the
canonical fields of a topic at times `t` (seconds from `T0_NS`), exactly as they should appear
in the normalised channel. Header stamps are the sample times; every message is logged
`LATENCY_NS` later, so a reader that used the log time instead would be visibly off.
"""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

T0_NS = 1_700_000_000_000_000_000  # header stamp of the first IMU sample
LATENCY_NS = 3_000_000  # log time = header stamp + this
DURATION_S = 3.0  # one 2.56 s window of the ros2-generic profile fits
TAU = 2 * math.pi

LAT0, LON0, ALT0 = 45.5017, -73.5673, 100.0  # the first GNSS fix
VELOCITY_ENU = (1.0, 0.5, 0.1)  # m/s: the GNSS antenna moves in a straight line
WGS84_A, WGS84_E2 = 6378137.0, 6.69437999014e-3

Values = dict[str, np.ndarray]


@dataclass(frozen=True)
class Stream:
    """One topic: its message type, its rate, and the canonical fields it carries."""

    topic: str
    msgtype: str
    channel: str  # canonical channel of the ros2-generic profile
    rate_hz: float
    offset_ns: int  # first header stamp after T0_NS
    values: Callable[[np.ndarray], Values]  # canonical field -> value at times t (s)
    message: Callable[[float], dict[str, Any]]  # nested message fields at time t (s)

    def stamps_ns(self, duration_s: float = DURATION_S) -> np.ndarray:
        count = int(duration_s * self.rate_hz) + 1
        return (
            T0_NS
            + self.offset_ns
            + np.round(np.arange(count) * 1e9 / self.rate_hz).astype(np.int64)
        )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def seconds(stamp_ns: np.ndarray | int) -> np.ndarray:
    return (np.asarray(stamp_ns, dtype=np.int64) - T0_NS) / 1e9


def _sin(t: np.ndarray, amp: float, hz: float, phase: float = 0.0, mean: float = 0.0) -> Any:
    return mean + amp * np.sin(TAU * hz * np.asarray(t, dtype=np.float64) + phase)


def _scalar(values: Values) -> dict[str, float]:
    return {k: float(v) for k, v in values.items()}


def _header(t: float) -> dict[str, Any]:
    ns = T0_NS + round(t * 1e9)
    return {
        "stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
        "frame_id": "base",
    }


def _xyz(v: dict[str, float], prefix: str) -> dict[str, float]:
    return {a: v[f"{prefix}.{a}"] for a in "xyz"}


def _yaw_quaternion(t: np.ndarray) -> Values:
    yaw = _sin(t, 0.4, 0.25)
    zero = np.zeros_like(yaw)
    return {
        "orientation.x": zero,
        "orientation.y": zero,
        "orientation.z": np.sin(yaw / 2),
        "orientation.w": np.cos(yaw / 2),
    }


# --- sensor_msgs/msg/Imu -----------------------------------------------------------------------


def imu_values(t: np.ndarray) -> Values:
    return {
        "linear_acceleration.x": _sin(t, 0.5, 1.0),
        "linear_acceleration.y": _sin(t, 0.3, 0.5, 1.0),
        "linear_acceleration.z": _sin(t, 0.2, 2.0, 0.0, 9.81),
        "angular_velocity.x": _sin(t, 0.1, 0.7),
        "angular_velocity.y": _sin(t, 0.05, 0.3, 2.0),
        "angular_velocity.z": _sin(t, 0.2, 0.4, 0.3),
        **_yaw_quaternion(t),
    }


def imu_message(t: float) -> dict[str, Any]:
    v = _scalar(imu_values(np.asarray(t)))
    return {
        "header": _header(t),
        "orientation": {a: v[f"orientation.{a}"] for a in "xyzw"},
        "angular_velocity": _xyz(v, "angular_velocity"),
        "linear_acceleration": _xyz(v, "linear_acceleration"),
    }


# --- sensor_msgs/msg/JointState ----------------------------------------------------------------

JOINTS = {"fl": 0.0, "fr": 1.5}  # joint name -> phase


def joint_values(t: np.ndarray) -> Values:
    out: Values = {}
    for name, phase in JOINTS.items():
        out[f"{name}.position"] = _sin(t, 0.8, 0.5, phase)
        out[f"{name}.velocity"] = _sin(t, 0.8 * TAU * 0.5, 0.5, phase + math.pi / 2)
        out[f"{name}.effort"] = _sin(t, 1.5, 0.8, phase, 2.0)
    return out


def joint_message(t: float) -> dict[str, Any]:
    v = _scalar(joint_values(np.asarray(t)))
    return {
        "header": _header(t),
        "name": list(JOINTS),
        **{f: [v[f"{n}.{f}"] for n in JOINTS] for f in ("position", "velocity", "effort")},
    }


# --- geometry_msgs/msg/WrenchStamped, one per wheel --------------------------------------------


def wrench_values(instance: str, phase: float) -> Callable[[np.ndarray], Values]:
    def values(t: np.ndarray) -> Values:
        return {
            f"{instance}.force.x": _sin(t, 5.0, 1.0, phase),
            f"{instance}.force.y": _sin(t, 2.0, 0.6, phase + 1.0),
            f"{instance}.force.z": _sin(t, 10.0, 1.5, phase, 100.0),
            f"{instance}.torque.x": _sin(t, 0.5, 0.9, phase),
            f"{instance}.torque.y": _sin(t, 0.4, 0.4, phase + 0.5),
            f"{instance}.torque.z": _sin(t, 0.3, 1.2, phase, -1.0),
        }

    return values


def wrench_message(instance: str, phase: float) -> Callable[[float], dict[str, Any]]:
    values = wrench_values(instance, phase)

    def message(t: float) -> dict[str, Any]:
        v = _scalar(values(np.asarray(t)))
        return {
            "header": _header(t),
            "wrench": {
                "force": _xyz(v, f"{instance}.force"),
                "torque": _xyz(v, f"{instance}.torque"),
            },
        }

    return message


# --- sensor_msgs/msg/NavSatFix -----------------------------------------------------------------

GNSS_OFFSET_NS = 11_000_000


def gnss_values(t: np.ndarray) -> Values:
    """A straight line from (LAT0, LON0, ALT0) at the first fix, with its ENU displacement."""
    dt = np.asarray(t, dtype=np.float64) - GNSS_OFFSET_NS / 1e9
    east, north, up = (v * dt for v in VELOCITY_ENU)
    lat0 = math.radians(LAT0)
    w = math.sqrt(1 - WGS84_E2 * math.sin(lat0) ** 2)
    meridian = WGS84_A * (1 - WGS84_E2) / w**3 + ALT0
    normal = (WGS84_A / w + ALT0) * math.cos(lat0)
    return {
        "latitude": LAT0 + np.degrees(north / meridian),
        "longitude": LON0 + np.degrees(east / normal),
        "altitude": ALT0 + up,
        "east": east,
        "north": north,
        "up": up,
    }


def gnss_message(t: float) -> dict[str, Any]:
    v = _scalar(gnss_values(np.asarray(t)))
    return {
        "header": _header(t),
        "status": {"status": 2, "service": 1},
        "latitude": v["latitude"],
        "longitude": v["longitude"],
        "altitude": v["altitude"],
        "position_covariance_type": 2,
    }


# --- nav_msgs/msg/Odometry ---------------------------------------------------------------------


def odometry_values(t: np.ndarray) -> Values:
    t = np.asarray(t, dtype=np.float64)
    return {
        "position.x": 0.8 * t,
        "position.y": _sin(t, 0.2, 0.3),
        "position.z": np.zeros_like(t),
        **_yaw_quaternion(t),
        "linear_velocity.x": np.full_like(t, 0.8),
        "linear_velocity.y": _sin(t, 0.2 * TAU * 0.3, 0.3, math.pi / 2),
        "linear_velocity.z": np.zeros_like(t),
        "angular_velocity.z": _sin(t, 0.4 * TAU * 0.25, 0.25, math.pi / 2),
    }


def odometry_message(t: float) -> dict[str, Any]:
    v = _scalar(odometry_values(np.asarray(t)))
    return {
        "header": _header(t),
        "child_frame_id": "base",
        "pose": {
            "pose": {
                "position": _xyz(v, "position"),
                "orientation": {a: v[f"orientation.{a}"] for a in "xyzw"},
            }
        },
        "twist": {
            "twist": {
                "linear": _xyz(v, "linear_velocity"),
                "angular": {"x": 0.0, "y": 0.0, "z": v["angular_velocity.z"]},
            }
        },
    }


IMU = Stream("/imu/data", "sensor_msgs/msg/Imu", "imu", 200.0, 0, imu_values, imu_message)
JOINTS_STREAM = Stream(
    "/joint_states",
    "sensor_msgs/msg/JointState",
    "joints",
    50.0,
    1_700_000,
    joint_values,
    joint_message,
)
WRENCH_FL = Stream(
    "/wheel_fl/wrench",
    "geometry_msgs/msg/WrenchStamped",
    "wrench",
    100.0,
    900_000,
    wrench_values("wheel_fl_wrench", 0.0),
    wrench_message("wheel_fl_wrench", 0.0),
)
WRENCH_FR = Stream(
    "/wheel_fr/wrench",
    "geometry_msgs/msg/WrenchStamped",
    "wrench",
    100.0,
    2_300_000,
    wrench_values("wheel_fr_wrench", 2.0),
    wrench_message("wheel_fr_wrench", 2.0),
)
GNSS = Stream(
    "/gps/fix", "sensor_msgs/msg/NavSatFix", "gnss", 5.0, GNSS_OFFSET_NS, gnss_values, gnss_message
)
ODOMETRY = Stream(
    "/odom", "nav_msgs/msg/Odometry", "odometry", 50.0, 4_100_000, odometry_values, odometry_message
)
STREAMS = (IMU, JOINTS_STREAM, WRENCH_FL, WRENCH_FR, GNSS, ODOMETRY)


# --- building messages -------------------------------------------------------------------------

_NUMPY = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def build(typestore: Typestore, msgtype: str, given: dict[str, Any]) -> Any:
    """A message of `msgtype` with the fields in `given` (nested dicts), zero elsewhere."""
    _consts, fields = typestore.fielddefs[msgtype]
    kwargs = {
        name: _field(typestore, node, detail, given.get(name)) for name, (node, detail) in fields
    }
    return typestore.types[msgtype](**kwargs)


def _field(typestore: Typestore, node: int, detail: Any, value: Any) -> Any:
    if node == Nodetype.NAME:
        return build(typestore, detail, value or {})
    if node == Nodetype.BASE:
        if value is not None:
            return value
        name = detail[0]
        return (
            "" if name == "string" else False if name == "bool" else 0.0 if "float" in name else 0
        )
    (subnode, subdetail), length = detail
    if subnode == Nodetype.BASE and subdetail[0] != "string":
        if value is None:
            value = [0] * (length if node == Nodetype.ARRAY else 0)
        return np.asarray(value, dtype=_NUMPY[subdetail[0]])
    items = value if value is not None else [None] * (length if node == Nodetype.ARRAY else 0)
    return [_field(typestore, subnode, subdetail, item) for item in items]


def ros2_typestore() -> Typestore:
    return get_typestore(Stores.ROS2_HUMBLE)


def ros1_typestore() -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC)


def _timeline(streams: Iterable[Stream], duration_s: float) -> list[tuple[int, Stream, float]]:
    """(log time, stream, header time in s) of every message, in log-time order."""
    items = [
        (int(ns) + LATENCY_NS, s, float(seconds(ns)))
        for s in streams
        for ns in s.stamps_ns(duration_s)
    ]
    return sorted(items, key=lambda item: (item[0], item[1].topic))


# --- writers -----------------------------------------------------------------------------------


def write_ros1(
    path: Path, streams: Iterable[Stream] = STREAMS, duration_s: float = DURATION_S
) -> Path:
    """A ROS 1 bag (rosbags.rosbag1.Writer, noetic message definitions)."""
    streams = list(streams)
    store = ros1_typestore()
    with Writer1(path) as writer:
        conns = {
            s.topic: writer.add_connection(s.topic, s.msgtype, typestore=store) for s in streams
        }
        for log_ns, s, t in _timeline(streams, duration_s):
            msg = build(store, s.msgtype, s.message(t))
            writer.write(conns[s.topic], log_ns, store.serialize_ros1(msg, s.msgtype))
    return path


def write_rosbag2(
    path: Path,
    storage: str = "sqlite3",
    streams: Iterable[Stream] = STREAMS,
    duration_s: float = DURATION_S,
    *,
    typestore: Typestore | None = None,
    messages: Iterable[tuple[int, Stream, float]] | None = None,
) -> Path:
    """A rosbag2 folder in sqlite3 or mcap storage (rosbags.rosbag2.Writer, version 9)."""
    streams = list(streams)
    store = typestore or ros2_typestore()
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns = {
            s.topic: writer.add_connection(s.topic, s.msgtype, typestore=store) for s in streams
        }
        timeline = messages if messages is not None else _timeline(streams, duration_s)
        for log_ns, s, t in timeline:
            msg = build(store, s.msgtype, s.message(t))
            writer.write(conns[s.topic], log_ns, store.serialize_cdr(msg, s.msgtype))
    return path


def write_split_rosbag2(
    path: Path,
    storage: str = "mcap",
    parts: int = 3,
    streams: Iterable[Stream] = STREAMS,
    duration_s: float = DURATION_S,
) -> Path:
    """A rosbag2 bag split into `parts` files, as `ros2 bag record --max-bag-duration` makes.

    rosbags' Writer cannot split, so each part is written as its own bag and the parts are
    then joined under one metadata.yaml that lists every file, as rosbag2 writes it.
    """
    streams = list(streams)
    timeline = _timeline(streams, duration_s)
    path.mkdir()
    infos = []
    for k in range(parts):
        part = path / f"part{k}"
        chunk = timeline[k * len(timeline) // parts : (k + 1) * len(timeline) // parts]
        write_rosbag2(part, storage, streams, messages=chunk)
        info = yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        (data,) = info["relative_file_paths"]
        name = f"{path.name}_{k}{Path(data).suffix}"
        (part / data).rename(path / name)
        shutil.rmtree(part)
        infos.append((name, info))
    _join_metadata(path, infos)
    return path


def _join_metadata(path: Path, infos: list[tuple[str, dict[str, Any]]]) -> None:
    first = infos[0][1]
    start = min(i["starting_time"]["nanoseconds_since_epoch"] for _, i in infos)
    end = max(
        i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"]
        for _, i in infos
    )
    counts: dict[str, int] = {}
    for _, info in infos:
        for topic in info["topics_with_message_count"]:
            name = topic["topic_metadata"]["name"]
            counts[name] = counts.get(name, 0) + topic["message_count"]
    topics = [
        {**t, "message_count": counts[t["topic_metadata"]["name"]]}
        for t in first["topics_with_message_count"]
    ]
    joined = {
        **first,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(i["message_count"] for _, i in infos),
        "topics_with_message_count": topics,
        "relative_file_paths": [name for name, _ in infos],
        "files": [
            {
                "path": name,
                "starting_time": info["starting_time"],
                "duration": info["duration"],
                "message_count": info["message_count"],
            }
            for name, info in infos
        ],
    }
    text = yaml.safe_dump({"rosbag2_bagfile_information": joined}, sort_keys=False)
    (path / "metadata.yaml").write_text(text)


def write_mcap(
    path: Path,
    streams: Iterable[Stream] = STREAMS,
    duration_s: float = DURATION_S,
    *,
    encoding: str = "cdr",
    encodings: dict[str, str] | None = None,
    profile: str | None = None,
    **options: Any,
) -> Path:
    """A plain MCAP file written with the mcap package.

    Each topic is encoded as `encodings[topic]` (default `encoding`): "cdr" (ros2msg schema),
    "ros1" (ros1msg schema, ROS 1 type names) or "json" (jsonschema schema, as Foxglove
    records). `options` go to mcap's Writer (use_statistics=False, use_summary_offsets=...).
    """
    streams = list(streams)
    chosen = {s.topic: (encodings or {}).get(s.topic, encoding) for s in streams}
    if profile is None:
        kinds = set(chosen.values())
        profile = "ros2" if kinds == {"cdr"} else "ros1" if kinds == {"ros1"} else ""
    stores = {"cdr": ros2_typestore(), "ros1": ros1_typestore()}
    with path.open("wb") as f:
        writer = McapWriter(f, **options)
        writer.start(profile=profile, library="terrainlog-tests")
        channels = {}
        for s in streams:
            name, schema_encoding, text = _mcap_schema(s, chosen[s.topic], stores)
            sid = writer.register_schema(name, schema_encoding, text.encode())
            channels[s.topic] = writer.register_channel(s.topic, chosen[s.topic], sid)
        for seq, (log_ns, s, t) in enumerate(_timeline(streams, duration_s)):
            data = _mcap_data(s, chosen[s.topic], t, stores)
            writer.add_message(channels[s.topic], log_ns, data, log_ns, seq)
        writer.finish()
    return path


def _mcap_schema(s: Stream, encoding: str, stores: dict[str, Typestore]) -> tuple[str, str, str]:
    if encoding == "json":
        return (
            s.msgtype,
            "jsonschema",
            json.dumps({"title": s.msgtype, **json_schema(s.message(0))}),
        )
    if encoding == "ros1":
        text, _ = stores["ros1"].generate_msgdef(s.msgtype, ros_version=1)
        return s.msgtype.replace("/msg/", "/"), "ros1msg", text
    text, _ = stores["cdr"].generate_msgdef(s.msgtype, ros_version=2)
    return s.msgtype, "ros2msg", text


def _mcap_data(s: Stream, encoding: str, t: float, stores: dict[str, Typestore]) -> bytes:
    if encoding == "json":
        return json.dumps(s.message(t)).encode()
    store = stores[encoding]
    msg = build(store, s.msgtype, s.message(t))
    if encoding == "ros1":
        return bytes(store.serialize_ros1(msg, s.msgtype))
    return bytes(store.serialize_cdr(msg, s.msgtype))


def write_mcap_cdr(path: Path, streams: Iterable[Stream] = STREAMS, **options: Any) -> Path:
    """A plain MCAP file (ros2 profile): CDR messages with ros2msg schemas."""
    return write_mcap(path, streams, encoding="cdr", **options)


def write_mcap_json(path: Path, streams: Iterable[Stream] = STREAMS, **options: Any) -> Path:
    """A plain MCAP file with JSON messages and jsonschema schemas."""
    return write_mcap(path, streams, encoding="json", **options)


def json_schema(value: Any) -> dict[str, Any]:
    """A jsonschema describing `value` (objects, arrays, numbers, strings)."""
    if isinstance(value, dict):
        return {"type": "object", "properties": {k: json_schema(v) for k, v in value.items()}}
    if isinstance(value, list):
        return {"type": "array", "items": json_schema(value[0]) if value else {}}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    return {"type": "number"}


WRITERS: dict[str, Callable[[Path], Path]] = {
    "ros1": lambda d: write_ros1(d / "run.bag"),
    "rosbag2-sqlite3": lambda d: write_rosbag2(d / "run_sqlite3", "sqlite3"),
    "rosbag2-mcap": lambda d: write_rosbag2(d / "run_mcap", "mcap"),
    "mcap-cdr": lambda d: write_mcap_cdr(d / "run_cdr.mcap"),
    "mcap-json": lambda d: write_mcap_json(d / "run_json.mcap"),
}


# --- damaging and inspecting files -------------------------------------------------------------


def storage_file(bag: Path) -> Path:
    """The one storage file (.db3 or .mcap) of an unsplit rosbag2 folder, by its metadata."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (name,) = info["relative_file_paths"]
    return bag / name


def strip_definitions(db3: Path) -> None:
    """Drop the message definitions of a sqlite3 rosbag2 file, as in bags before ROS 2 Iron."""
    if not db3.is_file():
        raise FileNotFoundError(db3)
    with sqlite3.connect(db3) as db:
        db.execute("DELETE FROM message_definitions")
    db.close()


def truncate(path: Path, fraction: float = 0.5) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    return path


def overwrite_middle(path: Path, size: int = 4096, byte: int = 0xA5) -> Path:
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid - size // 2 : mid + size // 2] = bytes([byte]) * size
    path.write_bytes(bytes(data))
    return path


def listing(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under `root` with its size and mtime: equal listings mean nothing changed."""
    if not root.exists():
        return {}
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def write_profile(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
