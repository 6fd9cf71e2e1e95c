"""Writing normalised MCAP: one file per log, blocks of about a second per message."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType, Writer

from terrainlog.channels import schema_dir, schema_text
from terrainlog.normalized.blocks import encode_block, encode_blocks, encode_segment
from terrainlog.normalized.format import (
    FORMAT_VERSION,
    META_CHANNELS,
    PROFILE_ATTACHMENT,
    SAMPLE_BLOCK_TYPE,
    SEGMENT_TYPE,
    SEGMENTS_TOPIC,
    VIEWER_PREFIX,
    block_typestore,
    topic_of,
)

__all__ = ["ChannelLayout", "NormalizedWriter"]


@cache
def _schema(msgtype: str) -> bytes:
    """The embedded ros2msg text of one of terrainlog's types (read once per process)."""
    return schema_text(msgtype).encode()


@cache
def _channels_yaml() -> bytes:
    """The channel vocabulary attached to every file (read once per process)."""
    return (schema_dir() / "channels.yaml").read_bytes()


class ChannelLayout:
    """What a channel's blocks hold: field names, units and the resampling method."""

    def __init__(self, name: str, fields: list[str], units: list[str], method: str) -> None:
        self.name = name
        self.fields = fields
        self.units = units
        self.method = method

    def as_json(self) -> dict[str, Any]:
        return {"fields": self.fields, "units": self.units, "method": self.method}


class NormalizedWriter:
    """Context manager writing one normalised log.

    `add_block` takes the values of one channel for clock samples first..first+n. Metadata and
    the profile attachment are written on close, after every block, so that the metadata can
    hold figures (valid counts, gaps) only known once the data is through.
    """

    def __init__(
        self,
        path: Path,
        *,
        clock_start_ns: int,
        rate_hz: float,
        layouts: list[ChannelLayout],
        profile_text: str,
        viewer_topics: bool = False,
    ) -> None:
        self.path = path
        self.clock_start_ns = clock_start_ns
        self.rate_hz = rate_hz
        self.layouts = {layout.name: layout for layout in layouts}
        self.profile_text = profile_text
        self.viewer_topics = viewer_topics
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channel_ids: dict[str, int] = {}
        self._viewer_id: int | None = None
        self.metadata: dict[str, dict[str, str]] = {}

    def __enter__(self) -> NormalizedWriter:
        self._file = self.path.open("wb")
        # lz4: 10% larger than zstd on float data, but 30% faster to read back (bench/).
        self._writer = Writer(self._file, compression=CompressionType.LZ4, chunk_size=1 << 20)
        self._writer.start(profile="ros2", library=f"terrainlog format {FORMAT_VERSION}")
        schema_id = self._writer.register_schema(
            name=SAMPLE_BLOCK_TYPE, encoding="ros2msg", data=_schema(SAMPLE_BLOCK_TYPE)
        )
        self._block_schema = schema_id
        for layout in self.layouts.values():
            self._register(layout)
        if self.viewer_topics and "imu" in self.layouts:
            imu_schema = self._writer.register_schema(
                name="sensor_msgs/msg/Imu",
                encoding="ros2msg",
                data=block_typestore().generate_msgdef("sensor_msgs/msg/Imu")[0].encode(),
            )
            self._viewer_id = self._writer.register_channel(
                topic=f"{VIEWER_PREFIX}imu", message_encoding="cdr", schema_id=imu_schema
            )
        return self

    def _register(self, layout: ChannelLayout) -> None:
        assert self._writer is not None
        self._channel_ids[layout.name] = self._writer.register_channel(
            topic=topic_of(layout.name),
            message_encoding="cdr",
            schema_id=self._block_schema,
            metadata={
                "channel": layout.name,
                **{k: json.dumps(v) for k, v in layout.as_json().items()},
            },
        )

    def add_channel(self, layout: ChannelLayout) -> None:
        """A channel known only once the data is through (derived channels)."""
        self.layouts[layout.name] = layout
        self._register(layout)

    def add_segments(self, rows: list[dict[str, Any]]) -> None:
        """The ingest-time segments, one message each, so that viewers can show them."""
        assert self._writer is not None
        if not rows:
            return
        schema = self._writer.register_schema(
            name=SEGMENT_TYPE, encoding="ros2msg", data=_schema(SEGMENT_TYPE)
        )
        channel = self._writer.register_channel(
            topic=SEGMENTS_TOPIC, message_encoding="cdr", schema_id=schema
        )
        nan = float("nan")
        for row in sorted(rows, key=lambda r: (r["start_ns"], r["kind"], r["member"])):
            data = encode_segment(
                segment_id=row["segment_id"],
                kind=row["kind"],
                member=row["member"],
                start_index=row["start_index"],
                end_index=row["end_index"],
                start_ns=row["start_ns"],
                end_ns=row["end_ns"],
                start_m=nan if row["start_m"] is None else row["start_m"],
                end_m=nan if row["end_m"] is None else row["end_m"],
                label=row["label"] or "",
                purity=nan if row["purity"] is None else row["purity"],
                params=row["params"],
            )
            stamp = row["start_ns"]
            self._writer.add_message(
                channel_id=channel, log_time=stamp, publish_time=stamp, data=data
            )

    def time_of(self, index: int) -> int:
        return self.clock_start_ns + round(index * 1e9 / self.rate_hz)

    def add_block(
        self,
        channel: str,
        first_index: int,
        values: npt.NDArray[np.float64],
        valid: npt.NDArray[np.uint8],
    ) -> None:
        assert self._writer is not None
        layout = self.layouts[channel]
        stamp = self.time_of(first_index)
        data = encode_block(
            values,
            valid,
            clock_start_ns=self.clock_start_ns,
            rate_hz=self.rate_hz,
            first_index=first_index,
            fields=tuple(layout.fields),
            units=tuple(layout.units),
        )
        self._writer.add_message(
            channel_id=self._channel_ids[channel], log_time=stamp, publish_time=stamp, data=data
        )
        if self._viewer_id is not None and channel == "imu":
            self._add_viewer_imu(layout, first_index, values, valid)

    def add_blocks(
        self,
        channel: str,
        first_index: int,
        values: npt.NDArray[np.float64],
        valid: npt.NDArray[np.uint8],
        block: int,
    ) -> None:
        """Clock samples first..first+n of one channel as blocks of `block` samples (the
        last may be shorter): the messages `add_block` would write for each, encoded at once."""
        if self._viewer_id is not None and channel == "imu":
            for i in range(0, valid.shape[0], block):
                part = slice(i, i + block)
                self.add_block(channel, first_index + i, values[:, part], valid[part])
            return
        assert self._writer is not None
        layout = self.layouts[channel]
        encoded = encode_blocks(
            values,
            valid,
            clock_start_ns=self.clock_start_ns,
            rate_hz=self.rate_hz,
            first_index=first_index,
            block=block,
            fields=tuple(layout.fields),
            units=tuple(layout.units),
        )
        channel_id, add = self._channel_ids[channel], self._writer.add_message
        for k, data in enumerate(encoded):
            stamp = self.time_of(first_index + k * block)
            add(channel_id=channel_id, log_time=stamp, publish_time=stamp, data=data)

    def _add_viewer_imu(
        self,
        layout: ChannelLayout,
        first_index: int,
        values: npt.NDArray[np.float64],
        valid: npt.NDArray[np.uint8],
    ) -> None:
        assert self._writer is not None and self._viewer_id is not None
        types = block_typestore().types
        col = {name: i for i, name in enumerate(layout.fields)}

        def vec(prefix: str, k: int) -> Any:
            get = [
                values[col[f"{prefix}.{a}"], k] if f"{prefix}.{a}" in col else 0.0 for a in "xyz"
            ]
            return types["geometry_msgs/msg/Vector3"](x=get[0], y=get[1], z=get[2])

        unknown = np.zeros(9)
        unknown[0] = -1.0  # covariance[0] = -1: orientation not given
        for k in np.flatnonzero(valid):
            stamp = self.time_of(first_index + int(k))
            msg = types["sensor_msgs/msg/Imu"](
                header=types["std_msgs/msg/Header"](
                    stamp=types["builtin_interfaces/msg/Time"](
                        sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000
                    ),
                    frame_id="base_link",
                ),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=unknown,
                angular_velocity=vec("angular_velocity", int(k)),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec("linear_acceleration", int(k)),
                linear_acceleration_covariance=np.zeros(9),
            )
            self._writer.add_message(
                channel_id=self._viewer_id,
                log_time=stamp,
                publish_time=stamp,
                data=bytes(block_typestore().serialize_cdr(msg, "sensor_msgs/msg/Imu")),
            )

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        assert self._writer is not None and self._file is not None
        try:
            if exc_type is None:
                self._finish()
                self._file.flush()  # synced with its batch when the store places it
        finally:
            self._file.close()

    def _finish(self) -> None:
        assert self._writer is not None
        self.metadata[META_CHANNELS] = {
            name: json.dumps(layout.as_json()) for name, layout in self.layouts.items()
        }
        for name, data in self.metadata.items():
            self._writer.add_metadata(name=name, data=data)
        # Stamped with the log's own clock, not the wall clock: the same log always gives
        # the same bytes, so the same object (and sha256) from any ingest, on any engine.
        stamp = self.clock_start_ns
        self._writer.add_attachment(
            create_time=stamp,
            log_time=stamp,
            name=PROFILE_ATTACHMENT,
            media_type="application/yaml",
            data=self.profile_text.encode(),
        )
        self._writer.add_attachment(
            create_time=stamp,
            log_time=stamp,
            name="channels.yaml",
            media_type="application/yaml",
            data=_channels_yaml(),
        )
        self._writer.finish()  # type: ignore[no-untyped-call]
