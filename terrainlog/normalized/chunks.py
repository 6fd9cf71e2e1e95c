"""Message reads through an MCAP file's chunk and message indexes.

The `mcap` reader parses every record of every chunk it opens into Python objects. A
normalised file's chunks hold all channels interleaved, and its last chunk also holds the
segment messages, whose log times span the whole log, so a window read through the `mcap`
reader parses thousands of records it then drops. This reader uses the indexes that every
chunked MCAP file written with message indexes carries: the chunk index (a chunk's byte
range and its messages' first and last log time) picks the chunks that overlap a time range
and hold a wanted channel; their message indexes say which hold a wanted message in the range,
and only those are read, decompressed and CRC-checked, and only the wanted messages are cut
out at the offsets their message index gives. Each message record found there is checked
against its index entry (opcode, channel, log time, length), so a damaged index is an error,
not wrong data. The summary section is parsed here too (`read_summary`), its chunk indexes
with `struct`.

Files without message indexes, or whose chunks use a compression this reader does not know,
are left to the `mcap` reader (`indexed_messages` returns None).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from typing import IO, Any

import lz4.frame  # type: ignore[import-untyped]
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import (
    AttachmentIndex,
    Channel,
    ChunkIndex,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.summary import Summary

__all__ = ["ChunkIndexError", "indexed_messages", "read_summary"]

_OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x05, 0x06, 0x07
_RECORD = struct.Struct("<BQ")  # opcode, content length
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel, entries' byte length
_KNOWN_COMPRESSION = ("", "lz4", "zstd")
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, offsets start, summary CRC
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")  # start, end, chunk offset, length, map bytes
_OFFSET = struct.Struct("<HQ")
_U32 = struct.Struct("<I")


class ChunkIndexError(ValueError):
    """A chunk or message index of the file does not match the records it points at."""


def read_summary(handle: IO[bytes]) -> Summary | None:
    """The file's summary section, its chunk indexes unpacked with `struct` (the `mcap`
    reader parses them field by field: most of the time it takes to open a long log), its
    other records with the `mcap` record readers. The summary CRC is checked where the file
    has one. None where the file has no summary or this parse does not take it (the `mcap`
    reader then reads it, as before)."""
    try:
        end = handle.seek(0, io.SEEK_END)
        handle.seek(end - len(_MAGIC) - _FOOTER.size)
        tail = handle.read(_FOOTER.size + len(_MAGIC))
        opcode, length, start, _offsets, crc = _FOOTER.unpack_from(tail)
        if opcode != 0x02 or length != _FOOTER.size - 9 or start == 0 or tail[-8:] != _MAGIC:
            return None
        handle.seek(start)
        section = handle.read(end - len(_MAGIC) - _FOOTER.size - start)
        if crc != 0 and zlib.crc32(tail[: _FOOTER.size - 4], zlib.crc32(section)) != crc:
            return None
        return _summary_of(section)
    except (OSError, ValueError, struct.error, UnicodeDecodeError, EOFError):
        return None


_READERS: dict[int, Any] = {
    0x03: Schema,
    0x04: Channel,
    0x0A: AttachmentIndex,
    0x0B: Statistics,
    0x0D: MetadataIndex,
}


def _summary_of(section: bytes) -> Summary:
    summary = Summary()
    at = 0
    while at < len(section):
        opcode, length = _RECORD.unpack_from(section, at)
        body = section[at + _RECORD.size : at + _RECORD.size + length]
        at += _RECORD.size + length
        if len(body) != length:
            raise ValueError("a summary record is cut short")
        if opcode == 0x08:
            summary.chunk_indexes.append(_chunk_index(body))
        elif opcode in _READERS:
            record = _READERS[opcode].read(ReadDataStream(io.BytesIO(body)))
            if isinstance(record, Statistics):
                summary.statistics = record
            elif isinstance(record, Schema):
                summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                summary.channels[record.id] = record
            elif isinstance(record, AttachmentIndex):
                summary.attachment_indexes.append(record)
            else:
                summary.metadata_indexes.append(record)
    return summary


def _chunk_index(body: bytes) -> ChunkIndex:
    start, end, offset, length, map_bytes = _CHUNK_INDEX_HEAD.unpack_from(body, 0)
    at = _CHUNK_INDEX_HEAD.size
    offsets = {}
    for k in range(map_bytes // _OFFSET.size):
        channel, position = _OFFSET.unpack_from(body, at + k * _OFFSET.size)
        offsets[channel] = position
    at += map_bytes
    (index_length,) = _U64.unpack_from(body, at)
    (name_length,) = _U32.unpack_from(body, at + 8)
    at += 12
    compression = body[at : at + name_length].decode()
    compressed, uncompressed = struct.unpack_from("<QQ", body, at + name_length)
    return ChunkIndex(
        message_start_time=start,
        message_end_time=end,
        chunk_start_offset=offset,
        chunk_length=length,
        message_index_offsets=offsets,
        message_index_length=index_length,
        compression=compression,
        compressed_size=compressed,
        uncompressed_size=uncompressed,
    )


def indexed_messages(
    handle: IO[bytes],
    summary: Summary,
    channel_ids: set[int],
    begin: int | None = None,
    end: int | None = None,
) -> Iterator[tuple[int, bytes]] | None:
    """(channel id, message data) of the messages of `channel_ids` logged in [begin, end),
    in file order; None when the file's indexes cannot serve the read (no chunk index, a
    chunk without message indexes, an unknown compression)."""
    chunks = summary.chunk_indexes
    if not chunks or any(
        not c.message_index_offsets or c.compression not in _KNOWN_COMPRESSION for c in chunks
    ):
        return None
    low = -1 if begin is None else begin
    high = None if end is None else end
    chosen = [
        c
        for c in sorted(chunks, key=lambda c: c.chunk_start_offset)
        if c.message_end_time >= low
        and (high is None or c.message_start_time < high)
        and not channel_ids.isdisjoint(c.message_index_offsets)
    ]
    return _messages(handle, chosen, channel_ids, low, high)


def _messages(
    handle: IO[bytes], chunks: list[ChunkIndex], channel_ids: set[int], low: int, high: int | None
) -> Iterator[tuple[int, bytes]]:
    for chunk in chunks:
        # The message indexes first: a chunk that overlaps the range only by its time span
        # (the segment messages at a file's end span the whole log) but holds no wanted
        # message in it is neither read nor decompressed.
        base = chunk.chunk_start_offset + chunk.chunk_length
        handle.seek(base)
        indexes = handle.read(chunk.message_index_length)
        wanted = _wanted_entries(indexes, chunk, channel_ids, low, high)
        if not wanted:
            continue
        handle.seek(chunk.chunk_start_offset)
        raw = handle.read(chunk.chunk_length)
        if len(raw) != chunk.chunk_length or len(indexes) != chunk.message_index_length:
            raise ChunkIndexError(f"chunk at byte {chunk.chunk_start_offset} is cut short")
        records = _records(raw, chunk)
        for channel, log_time, offset in wanted:
            yield channel, _message_at(records, offset, channel, log_time)


def _records(raw: bytes, chunk: ChunkIndex) -> bytes:
    """The chunk's records, decompressed and checked against its CRC."""
    opcode, _length = _RECORD.unpack_from(raw, 0)
    if opcode != _OP_CHUNK:
        raise ChunkIndexError(f"no chunk record at byte {chunk.chunk_start_offset}")
    _start, _end, size, crc, name_length = _CHUNK_HEAD.unpack_from(raw, _RECORD.size)
    at = _RECORD.size + _CHUNK_HEAD.size
    compression = raw[at : at + name_length].decode()
    at += name_length
    (data_length,) = _U64.unpack_from(raw, at)
    at += _U64.size
    if at + data_length > chunk.chunk_length:
        raise ChunkIndexError(f"chunk at byte {chunk.chunk_start_offset} overruns its length")
    data = raw[at : at + data_length]
    if compression == "lz4":
        records = bytes(lz4.frame.decompress(data))
    elif compression == "zstd":
        records = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "":
        records = data
    else:
        raise ChunkIndexError(f"chunk at byte {chunk.chunk_start_offset}: {compression!r}")
    if len(records) != size:
        raise ChunkIndexError(
            f"chunk at byte {chunk.chunk_start_offset} holds {len(records)} bytes, not {size}"
        )
    if crc != 0 and zlib.crc32(records) != crc:
        raise ChunkIndexError(f"chunk at byte {chunk.chunk_start_offset} fails its CRC")
    return records


def _wanted_entries(
    raw: bytes, chunk: ChunkIndex, channel_ids: set[int], low: int, high: int | None
) -> list[tuple[int, int, int]]:
    """(channel, log time, offset) of the chunk's messages of `channel_ids` in the time
    range, by offset, from its message indexes (`raw`, which follow the chunk)."""
    base = chunk.chunk_start_offset + chunk.chunk_length
    found: list[tuple[int, int, int]] = []
    for channel, position in chunk.message_index_offsets.items():
        if channel not in channel_ids:
            continue
        at = position - base
        if not 0 <= at <= len(raw) - _INDEX_HEAD.size:
            raise ChunkIndexError(f"message index of channel {channel} lies outside its chunk")
        opcode, _length, indexed, entries_bytes = _INDEX_HEAD.unpack_from(raw, at)
        at += _INDEX_HEAD.size
        if opcode != _OP_MESSAGE_INDEX or indexed != channel or at + entries_bytes > len(raw):
            raise ChunkIndexError(f"message index of channel {channel} does not read")
        entries = np.frombuffer(raw, dtype="<u8", count=entries_bytes // 8, offset=at)
        times, offsets = entries[0::2].astype(np.int64), entries[1::2]
        keep = times >= low if high is None else (times >= low) & (times < high)
        found += [
            (channel, int(t), int(o)) for t, o in zip(times[keep], offsets[keep], strict=True)
        ]
    found.sort(key=lambda entry: entry[2])
    return found


def _message_at(records: bytes, offset: int, channel: int, log_time: int) -> bytes:
    """The data of the message record at `offset`, checked against its index entry."""
    if offset + _MESSAGE_HEAD.size > len(records):
        raise ChunkIndexError(f"message index points past its chunk (offset {offset})")
    opcode, length, found, _seq, logged, _published = _MESSAGE_HEAD.unpack_from(records, offset)
    stop = offset + _RECORD.size + length
    if opcode != _OP_MESSAGE or found != channel or logged != log_time or stop > len(records):
        raise ChunkIndexError(f"message index entry at offset {offset} names no such message")
    return records[offset + _MESSAGE_HEAD.size : stop]
