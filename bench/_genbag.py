"""A synthetic ROS 2 bag for the benchmarks: IMU, joint states and force-torque sensors.

Topics (rates are options of `generate`):
  /imu/data             sensor_msgs/msg/Imu               400 Hz
  /joint_states         sensor_msgs/msg/JointState        200 Hz, 12 joints
  /ft/<leg>             geometry_msgs/msg/WrenchStamped   200 Hz, 4 topics

Serialising millions of messages one by one with rosbags would take longer than ingesting
them, so each message type is serialised once with rosbags as a template, the byte offsets of
its numeric fields are found from marker values, and whole arrays of messages are filled in
with numpy. The first messages are deserialised again with rosbags and checked, so the bytes
are exactly what rosbags' own serialiser writes.

Run alone: python bench/_genbag.py OUT_FOLDER [--gb 0.05] [--storage mcap|sqlite3]
"""

from __future__ import annotations

import argparse
import math
import shutil
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

JOINTS = [f"{leg}_{part}" for leg in ("fl", "fr", "rl", "rr") for part in ("hip", "thigh", "knee")]
LEGS = ["fl", "fr", "rl", "rr"]
MARK = 7.0e12  # marker floats: MARK + i never occurs otherwise
MARK_U32 = 0x5EC0_0000  # marker for header.stamp.sec; nanosec uses MARK_U32 + 1


@dataclass
class Layout:
    """A serialised template message and where its numeric fields lie in it."""

    msgtype: str
    template: bytes
    float_offsets: dict[str, int]  # field path -> offset of its float64
    sec_offset: int
    nanosec_offset: int

    def fill(self, stamps_ns: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
        """(n, size) uint8 array: n copies of the template with stamps and values put in."""
        n, size = len(stamps_ns), len(self.template)
        buf = np.tile(np.frombuffer(self.template, np.uint8), n).reshape(n, size)

        def put(offset: int, dtype: str, column: np.ndarray) -> None:
            width = np.dtype(dtype).itemsize
            buf[:, offset : offset + width] = (
                np.ascontiguousarray(column, dtype=dtype).view(np.uint8).reshape(n, width)
            )

        put(self.sec_offset, "<u4", stamps_ns // 1_000_000_000)
        put(self.nanosec_offset, "<u4", stamps_ns % 1_000_000_000)
        for path, offset in self.float_offsets.items():
            put(offset, "<f8", values[path])
        return buf


def _find(data: bytes, packed: bytes, what: str) -> int:
    at = data.find(packed)
    if at < 0 or data.find(packed, at + 1) >= 0:
        raise AssertionError(f"marker of {what} not found exactly once in the template")
    return at


def _layout(
    ts: Typestore, msgtype: str, build: Callable[[Any, Callable[[str], float]], Any]
) -> Layout:
    """Serialise `build(stamp, mark)` where mark(path) hands out unique markers; find them."""
    types = ts.types
    names: list[str] = []

    def mark(path: str) -> float:
        names.append(path)
        return MARK + len(names) - 1

    stamp = types["builtin_interfaces/msg/Time"](sec=MARK_U32, nanosec=MARK_U32 + 1)
    data = bytes(ts.serialize_cdr(build(stamp, mark), msgtype))
    offsets = {p: _find(data, struct.pack("<d", MARK + i), p) for i, p in enumerate(names)}
    return Layout(
        msgtype=msgtype,
        template=data,
        float_offsets=offsets,
        sec_offset=_find(data, struct.pack("<I", MARK_U32), "sec"),
        nanosec_offset=_find(data, struct.pack("<I", MARK_U32 + 1), "nanosec"),
    )


def _header(types: Any, stamp: Any, frame: str) -> Any:
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def layouts(ts: Typestore) -> dict[str, Layout]:
    t = ts.types

    def vec(prefix: str, mark: Callable[[str], float]) -> Any:
        return t["geometry_msgs/msg/Vector3"](
            x=mark(f"{prefix}.x"), y=mark(f"{prefix}.y"), z=mark(f"{prefix}.z")
        )

    def imu(stamp: Any, mark: Callable[[str], float]) -> Any:
        return t["sensor_msgs/msg/Imu"](
            header=_header(t, stamp, "imu_link"),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=mark("orientation.x"),
                y=mark("orientation.y"),
                z=mark("orientation.z"),
                w=mark("orientation.w"),
            ),
            orientation_covariance=np.full(9, 1e-4),
            angular_velocity=vec("angular_velocity", mark),
            angular_velocity_covariance=np.full(9, 1e-5),
            linear_acceleration=vec("linear_acceleration", mark),
            linear_acceleration_covariance=np.full(9, 1e-3),
        )

    def joints(stamp: Any, mark: Callable[[str], float]) -> Any:
        arrays = {
            key: np.array([mark(f"{key}[{i}]") for i in range(len(JOINTS))])
            for key in ("position", "velocity", "effort")
        }
        return t["sensor_msgs/msg/JointState"](
            header=_header(t, stamp, "base_link"), name=list(JOINTS), **arrays
        )

    def wrench(stamp: Any, mark: Callable[[str], float]) -> Any:
        return t["geometry_msgs/msg/WrenchStamped"](
            header=_header(t, stamp, "ft_link"),
            wrench=t["geometry_msgs/msg/Wrench"](
                force=vec("wrench.force", mark), torque=vec("wrench.torque", mark)
            ),
        )

    return {
        "imu": _layout(ts, "sensor_msgs/msg/Imu", imu),
        "joints": _layout(ts, "sensor_msgs/msg/JointState", joints),
        "wrench": _layout(ts, "geometry_msgs/msg/WrenchStamped", wrench),
    }


def _imu_values(t_s: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n = len(t_s)
    yaw = 0.05 * t_s
    noise = rng.normal(0.0, 1.0, (6, n))
    return {
        "orientation.x": np.zeros(n),
        "orientation.y": np.zeros(n),
        "orientation.z": np.sin(yaw / 2),
        "orientation.w": np.cos(yaw / 2),
        "angular_velocity.x": 0.02 * noise[0],
        "angular_velocity.y": 0.02 * noise[1],
        "angular_velocity.z": 0.05 + 0.01 * noise[2],
        "linear_acceleration.x": 0.3 * np.sin(2 * np.pi * 1.5 * t_s) + 0.05 * noise[3],
        "linear_acceleration.y": 0.05 * noise[4],
        "linear_acceleration.z": 9.81 + 0.2 * noise[5],
    }


def _joint_values(t_s: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for i in range(len(JOINTS)):
        phase = 2 * np.pi * 1.5 * t_s + i
        out[f"position[{i}]"] = 0.4 * np.sin(phase)
        out[f"velocity[{i}]"] = 0.4 * 2 * np.pi * 1.5 * np.cos(phase)
        out[f"effort[{i}]"] = 5.0 * np.sin(phase + 0.3) + rng.normal(0.0, 0.2, len(t_s))
    return out


def _wrench_values(t_s: np.ndarray, rng: np.random.Generator, leg: int) -> dict[str, np.ndarray]:
    n = len(t_s)
    contact = np.maximum(0.0, np.sin(2 * np.pi * 1.5 * t_s + leg * np.pi / 2))
    noise = rng.normal(0.0, 1.0, (6, n))
    return {
        "wrench.force.x": 5.0 * noise[0],
        "wrench.force.y": 5.0 * noise[1],
        "wrench.force.z": 150.0 * contact + 2.0 * noise[2],
        "wrench.torque.x": 0.5 * noise[3],
        "wrench.torque.y": 0.5 * noise[4],
        "wrench.torque.z": 0.1 * noise[5],
    }


@dataclass
class BagInfo:
    path: Path
    storage: str
    bytes: int  # on disk, every file of the folder
    payload_bytes: int  # serialised message data
    messages: int
    duration_s: float
    topics: dict[str, int]  # topic -> messages
    seconds: float  # time it took to generate

    def as_json(self) -> dict[str, Any]:
        return {**vars(self), "path": str(self.path)}


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _check(ts: Typestore, layout: Layout, data: bytes, stamp_ns: int, values: Any) -> None:
    """Deserialise one filled message with rosbags; its stamp and every field must match."""
    msg = ts.deserialize_cdr(data, layout.msgtype)
    got = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    assert got == stamp_ns, (layout.msgtype, got, stamp_ns)
    for path in layout.float_offsets:
        obj: Any = msg
        for token in path.replace("]", "").split("."):
            name, _, index = token.partition("[")
            obj = getattr(obj, name)
            if index:
                obj = obj[int(index)]
        assert float(obj) == float(values[path][0]), (layout.msgtype, path, obj)


def generate(
    out: Path,
    *,
    gb: float = 1.0,
    storage: str = "mcap",
    imu_hz: float = 400.0,
    joints_hz: float = 200.0,
    wrench_hz: float = 200.0,
    seed: int = 1,
    progress: bool = True,
) -> BagInfo:
    """Write a rosbag2 folder `out` (must not exist) of at least about `gb` GB on disk."""
    started = time.perf_counter()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    lay = layouts(ts)
    rng = np.random.default_rng(seed)
    topics = [("/imu/data", "imu", imu_hz, None), ("/joint_states", "joints", joints_hz, None)]
    topics += [(f"/ft/{leg}", "wrench", wrench_hz, i) for i, leg in enumerate(LEGS)]
    # bytes on disk per second of data; the storage adds about 45 bytes per message (record
    # header, index entry), counted as 40 so that the bag comes out at least `gb` GB
    per_second = sum(hz * (len(lay[kind].template) + 40) for _, kind, hz, _ in topics)
    duration = max(1.0, math.ceil(gb * 1e9 / per_second))
    t0_ns = 1_700_000_000_000_000_000
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(out, version=Writer.VERSION_LATEST, storage_plugin=plugin)
    counts = dict.fromkeys((name for name, *_ in topics), 0)
    payload = 0
    step = 30.0  # seconds of data generated at once
    with writer:
        conns = {
            name: writer.add_connection(name, lay[kind].msgtype, typestore=ts)
            for name, kind, _, _ in topics
        }
        checked: set[str] = set()
        s0 = 0.0
        while s0 < duration:
            s1 = min(s0 + step, duration)
            parts = []
            for name, kind, hz, leg in topics:
                k = np.arange(math.ceil(s0 * hz), math.ceil(s1 * hz), dtype=np.int64)
                stamps = t0_ns + np.round(k * (1e9 / hz)).astype(np.int64)
                t_s = (stamps - t0_ns) / 1e9
                if kind == "imu":
                    values = _imu_values(t_s, rng)
                elif kind == "joints":
                    values = _joint_values(t_s, rng)
                else:
                    values = _wrench_values(t_s, rng, int(leg or 0))
                rows = lay[kind].fill(stamps, values)
                if name not in checked and len(stamps):
                    _check(ts, lay[kind], rows[0].tobytes(), int(stamps[0]), values)
                    checked.add(name)
                latency = rng.integers(100_000, 900_000, len(stamps))  # receive 0.1-0.9 ms later
                parts.append((name, stamps + latency, rows))
            log_times = np.concatenate([p[1] for p in parts])
            which = np.concatenate([np.full(len(p[1]), i) for i, p in enumerate(parts)])
            index = np.concatenate([np.arange(len(p[1])) for p in parts])
            for j in np.argsort(log_times, kind="stable"):
                name, _, rows = parts[which[j]]
                data = rows[index[j]].tobytes()
                writer.write(conns[name], int(log_times[j]), data)
                payload += len(data)
            for name, stamps, _ in parts:
                counts[name] += len(stamps)
            if progress:
                print(
                    f"\r  generating bag: {s1:,.0f}/{duration:,.0f} s of data", end="", flush=True
                )
            s0 = s1
    if progress:
        print()
    return BagInfo(
        path=out,
        storage=storage,
        bytes=folder_bytes(out),
        payload_bytes=payload,
        messages=sum(counts.values()),
        duration_s=float(duration),
        topics=counts,
        seconds=time.perf_counter() - started,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path, help="rosbag2 folder to create")
    parser.add_argument("--gb", type=float, default=0.05, help="size on disk, GB")
    parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    args = parser.parse_args()
    if args.out.exists():
        shutil.rmtree(args.out)
    info = generate(args.out, gb=args.gb, storage=args.storage)
    print(info)


if __name__ == "__main__":
    main()
