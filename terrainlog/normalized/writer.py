"""Writing normalised MCAP: one file per log, blocks of about a second per message."""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import numpy.typing as npt
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from terrainlog.channels import schema_dir, schema_text
from terrainlog.normalized.blocks import SegmentEncoder, encode_block, encode_blocks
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

__all__ = ["BatchWriter", "ChannelLayout", "NormalizedWriter"]


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = _MESSAGE_HEAD.size - 9  # the record's length counts from the channel id


# What add_messages reads and updates of mcap's chunk builder and statistics.
_CHUNK_STATE = ("num_messages", "message_start_time", "message_end_time", "message_indices")
_STATISTICS_STATE = (
    "message_count",
    "message_start_time",
    "message_end_time",
    "channel_message_counts",
)


class BatchWriter(Writer):
    """mcap's `Writer` with `add_messages`: many messages of one channel at once, giving the
    records, message indexes, statistics and chunk boundaries that one `add_message` per
    message gives, byte for byte, at a fraction of its per-message cost (a Message object and
    six small writes each). Where this mcap version's writer does not have the state it
    needs, `add_messages` calls `add_message` per message."""

    def __init__(self, output: IO[Any], *, compression: CompressionType, chunk_size: int) -> None:
        super().__init__(output, compression=compression, chunk_size=chunk_size)
        self._limit = chunk_size
        try:
            self._stats = getattr(self, "_Writer__statistics")  # noqa: B009 - name-mangled
            self._chunk = getattr(self, "_Writer__chunk_builder")  # noqa: B009
            self._finalize = getattr(self, "_Writer__finalize_chunk")  # noqa: B009
            self._fast = (
                callable(self._finalize)
                and hasattr(self._chunk.record_writer, "_buffer")
                and all(hasattr(self._chunk, a) for a in _CHUNK_STATE)
                and all(hasattr(self._stats, a) for a in _STATISTICS_STATE)
            )
        except AttributeError:
            self._fast = False

    def add_messages(self, channel_id: int, stamps: Sequence[int], datas: Sequence[bytes]) -> None:
        """`add_message(channel_id, t, data, publish_time=t)` for each (t, data) in turn."""
        if not self._fast:
            for stamp, data in zip(stamps, datas, strict=True):
                self.add_message(
                    channel_id=channel_id, log_time=stamp, data=data, publish_time=stamp
                )
            return
        if not stamps:
            return
        stats = self._stats
        first, last = min(stamps), max(stamps)
        if stats.message_count == 0:
            stats.message_start_time = first
        stats.message_start_time = min(stats.message_start_time, first)
        stats.message_end_time = max(stats.message_end_time, last)
        stats.message_count += len(stamps)
        stats.channel_message_counts[channel_id] += len(stamps)
        pack, fixed = _MESSAGE_HEAD.pack, _MESSAGE_FIXED
        heads = [
            pack(_MESSAGE_OPCODE, fixed + len(d), channel_id, 0, t, t)
            for t, d in zip(stamps, datas, strict=True)
        ]
        sizes = np.fromiter((len(d) for d in datas), np.int64, len(datas)) + _MESSAGE_HEAD.size
        batch = _Messages(channel_id, stamps, heads, datas, sizes)
        i = 0
        while i < len(stamps):
            i = self._add_to_chunk(batch, i)

    def _add_to_chunk(self, batch: _Messages, i: int) -> int:
        """Messages i.. of `batch` into the open chunk, up to the one after which
        `add_message` would close it (closed here too); the first message not written."""
        chunk = self._chunk
        buffer = chunk.record_writer._buffer
        at = buffer.tell()
        ends = np.cumsum(batch.sizes[i:]) + at
        # add_message closes the chunk after the first message that takes it past the limit
        stop = i + min(int(np.searchsorted(ends, self._limit, side="right")) + 1, len(ends))
        group = batch.stamps[i:stop]
        if chunk.num_messages == 0:
            chunk.message_start_time = group[0]
        chunk.message_start_time = min(chunk.message_start_time, *group)
        chunk.message_end_time = max(chunk.message_end_time, *group)
        index = chunk.message_indices.get(batch.channel_id)
        if index is None:
            index = chunk.message_indices[batch.channel_id] = _PackedMessageIndex(
                channel_id=batch.channel_id, records=[]
            )
        starts = [at, *(ends[: stop - i - 1].tolist())]
        index.records.extend(zip(group, starts, strict=True))
        chunk.num_messages += stop - i
        heads, datas = batch.heads, batch.datas
        buffer.write(b"".join(part for k in range(i, stop) for part in (heads[k], datas[k])))
        if buffer.tell() > self._limit:
            self._finalize()
        return stop


class _PackedMessageIndex(MessageIndex):
    """A chunk's message index written with its (time, offset) pairs packed at once: the
    bytes of `MessageIndex.write`, which makes two small writes a message."""

    def write(self, stream: RecordBuilder) -> None:
        pairs = np.array(self.records, dtype="<u8").reshape(-1, 2).tobytes()
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(pairs))
        stream.write(pairs)
        stream.finish_record()  # type: ignore[no-untyped-call]


@dataclass
class _Messages:
    """A batch of one channel's messages: stamps, record heads, payloads, record sizes."""

    channel_id: int
    stamps: Sequence[int]
    heads: list[bytes]
    datas: Sequence[bytes]
    sizes: npt.NDArray[np.int64]


@cache
def _schema(msgtype: str) -> bytes:
    """The embedded ros2msg text of one of terrainlog's types (read once per process)."""
    return schema_text(msgtype).encode()


@cache
def _channels_yaml() -> bytes:
    """The channel vocabulary attached to every file (read once per process)."""
    return (schema_dir() / "channels.yaml").read_bytes()


SEGMENT_BATCH = 1024  # segment messages encoded before they are written


def _segment_message(encoder: SegmentEncoder, row: dict[str, Any]) -> bytes:
    """The Segment message of one segment row."""
    nan = float("nan")
    return encoder.encode(
        segment_id=row["segment_id"],
        kind=row["kind"],
        member=row["member"],
        label=row["label"] or "",
        params=row["params"],
        numbers=(
            row["start_index"],
            row["end_index"],
            row["start_ns"],
            row["end_ns"],
            nan if row["start_m"] is None else row["start_m"],
            nan if row["end_m"] is None else row["end_m"],
        ),
        purity=nan if row["purity"] is None else row["purity"],
    )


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
        self._writer: BatchWriter | None = None
        self._channel_ids: dict[str, int] = {}
        self._viewer_id: int | None = None
        self.metadata: dict[str, dict[str, str]] = {}

    def __enter__(self) -> NormalizedWriter:
        self._file = self.path.open("wb")
        # lz4: 10% larger than zstd on float data, but 30% faster to read back (bench/).
        self._writer = BatchWriter(self._file, compression=CompressionType.LZ4, chunk_size=1 << 20)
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
        ordered = sorted(rows, key=lambda r: (r["start_ns"], r["kind"], r["member"]))
        encoder = SegmentEncoder()
        for k in range(0, len(ordered), SEGMENT_BATCH):
            part = ordered[k : k + SEGMENT_BATCH]
            datas = [_segment_message(encoder, row) for row in part]
            self._writer.add_messages(channel, [row["start_ns"] for row in part], datas)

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
        stamps = [self.time_of(first_index + k * block) for k in range(len(encoded))]
        self._writer.add_messages(self._channel_ids[channel], stamps, encoded)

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
