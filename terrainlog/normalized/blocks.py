"""Decoding SampleBlock messages straight from their CDR bytes.

rosbags decodes any schema; this decoder knows the one layout of terrainlog_msgs/msg/SampleBlock
and turns a message into numpy views without building Python objects, which is what makes the
training read path fast. It is used only when the file's schema is exactly the one in
`schemas/`; a test checks it against rosbags on every kind of block.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "BlockDecoder",
    "DecodedBlock",
    "SegmentEncoder",
    "decode_block",
    "encode_block",
    "encode_blocks",
    "encode_segment",
]

_HEAD = struct.Struct("<qdQI")  # clock_start_ns, rate_hz, first_index, sample_count
_U32 = struct.Struct("<I")


@dataclass
class DecodedBlock:
    first_index: int
    sample_count: int
    fields: list[str]
    values: npt.NDArray[np.float64]  # (fields, samples)
    valid: npt.NDArray[np.uint8]


_BASE = 4  # the CDR encapsulation header; alignment counts from after it


def _strings(data: bytes, p: int) -> tuple[list[str], int]:
    p = (p + 3) & ~3
    (count,) = _U32.unpack_from(data, _BASE + p)
    p += 4
    out = []
    for _ in range(count):
        p = (p + 3) & ~3
        (size,) = _U32.unpack_from(data, _BASE + p)
        p += 4
        out.append(data[_BASE + p : _BASE + p + size - 1].decode())
        p += size
    return out, p


class BlockDecoder:
    """Decodes SampleBlocks; the field and unit lists of a channel repeat in every block, so
    they are parsed once and afterwards only compared as bytes."""

    def __init__(self) -> None:
        self._known: list[tuple[bytes, list[str], int]] = []  # (string bytes, fields, end)

    def _names(self, data: bytes) -> tuple[list[str], int]:
        begin = _BASE + _HEAD.size
        for prefix, fields, end in self._known:
            if data.startswith(prefix, begin):
                return fields, end
        fields, p = _strings(data, _HEAD.size)
        _units, p = _strings(data, p)
        self._known.insert(0, (bytes(data[begin : _BASE + p]), fields, p))
        del self._known[64:]  # a store holds few layouts; keep the scan short
        return fields, p

    def decode(self, data: bytes) -> DecodedBlock:
        if data[1] != 1:
            raise ValueError("SampleBlock is not little-endian CDR")
        _start, _rate, first, count = _HEAD.unpack_from(data, _BASE)
        fields, p = self._names(data)
        p = (p + 3) & ~3
        (n_values,) = _U32.unpack_from(data, _BASE + p)
        p = (p + 4 + 7) & ~7
        values = np.frombuffer(data, dtype="<f8", count=n_values, offset=_BASE + p)
        p += 8 * n_values
        p = (p + 3) & ~3
        (n_valid,) = _U32.unpack_from(data, _BASE + p)
        valid = np.frombuffer(data, dtype=np.uint8, count=n_valid, offset=_BASE + p + 4)
        return DecodedBlock(first, count, fields, values.reshape(len(fields), count), valid)


def decode_block(data: bytes) -> DecodedBlock:
    """One little-endian CDR SampleBlock, as numpy views of `data`."""
    return BlockDecoder().decode(data)


def _pad(buffer: bytearray, alignment: int) -> None:
    buffer.extend(b"\0" * (-(len(buffer) - _BASE) % alignment))


def _encode_strings(buffer: bytearray, items: list[str]) -> None:
    _pad(buffer, 4)
    buffer.extend(_U32.pack(len(items)))
    for item in items:
        raw = item.encode()
        _pad(buffer, 4)
        buffer.extend(_U32.pack(len(raw) + 1))
        buffer.extend(raw + b"\0")


@lru_cache(maxsize=256)
def _names_bytes(fields: tuple[str, ...], units: tuple[str, ...]) -> bytes:
    """The CDR of the two string lists, which follow the 28-byte head (4-aligned there)."""
    buffer = bytearray(_BASE + _HEAD.size)
    _encode_strings(buffer, list(fields))
    _encode_strings(buffer, list(units))
    return bytes(buffer[_BASE + _HEAD.size :])


@lru_cache(maxsize=256)
def _names_prefix(fields: tuple[str, ...], units: tuple[str, ...]) -> tuple[bytes, int]:
    """The two string lists and the padding before the values' length, and the position
    (after the encapsulation header) that length ends at."""
    names = _names_bytes(fields, units)
    at = _HEAD.size + len(names)
    pad = -at % 4
    return names + _ZEROS[pad], at + pad + 4


_CDR_LE = b"\x00\x01\x00\x00"
_ZEROS = tuple(b"\0" * n for n in range(8))


def encode_block(
    values: npt.NDArray[np.float64],
    valid: npt.NDArray[np.uint8],
    *,
    clock_start_ns: int,
    rate_hz: float,
    first_index: int,
    fields: tuple[str, ...],
    units: tuple[str, ...],
) -> bytes:
    """A SampleBlock as little-endian CDR, byte for byte what rosbags would write; the
    arrays' bytes are joined in without an intermediate copy."""
    count = int(valid.shape[0])
    prefix, at = _names_prefix(fields, units)
    flat = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    parts: list[Any] = [
        _CDR_LE,
        _HEAD.pack(clock_start_ns, rate_hz, first_index, count),
        prefix,
        _U32.pack(flat.size),
    ]
    if flat.size:
        pad = -at % 8
        parts += [_ZEROS[pad], flat.data]
        at += pad + 8 * flat.size
    parts += [_ZEROS[-at % 4], _U32.pack(count), np.ascontiguousarray(valid, dtype=np.uint8).data]
    return b"".join(parts)


_HEAD_ROW = np.dtype([("start", "<i8"), ("rate", "<f8"), ("first", "<u8"), ("count", "<u4")])


_GROUP_BYTES = 1 << 16  # messages laid out at once: small enough for the C heap to reuse


def encode_blocks(
    values: npt.NDArray[np.float64],
    valid: npt.NDArray[np.uint8],
    *,
    clock_start_ns: int,
    rate_hz: float,
    first_index: int,
    block: int,
    fields: tuple[str, ...],
    units: tuple[str, ...],
) -> list[bytes]:
    """The SampleBlocks of clock samples first_index.. of values (fields, samples), `block`
    samples each (the last may be shorter): what `encode_block` gives for each, byte for
    byte, the whole blocks laid out by numpy a group at a time."""
    n = values.shape[1]
    whole = n // block
    head = (clock_start_ns, rate_hz, block, fields, units)
    group = max(1, _GROUP_BYTES // (8 * block * max(values.shape[0], 1) + block + 64))
    out: list[bytes] = []
    for k in range(0, whole, group):
        part = slice(k * block, min(k + group, whole) * block)
        out += _whole_blocks(values[:, part], valid[part], first_index + part.start, *head)
    rest = whole * block
    if rest < n:
        out.append(
            encode_block(
                values[:, rest:],
                valid[rest:],
                clock_start_ns=clock_start_ns,
                rate_hz=rate_hz,
                first_index=first_index + rest,
                fields=fields,
                units=units,
            )
        )
    return out


def _whole_blocks(  # noqa: PLR0917 - encode_blocks' own helper, called in one place
    values: npt.NDArray[np.float64],
    valid: npt.NDArray[np.uint8],
    first_index: int,
    clock_start_ns: int,
    rate_hz: float,
    block: int,
    fields: tuple[str, ...],
    units: tuple[str, ...],
) -> list[bytes]:
    """Blocks of exactly `block` samples, one row of a byte array each."""
    width, whole = values.shape[0], values.shape[1] // block
    prefix, at = _names_prefix(fields, units)
    size = width * block
    pad_values = -at % 8 if size else 0
    fixed = _CDR_LE + bytes(_HEAD.size) + prefix + _U32.pack(size) + _ZEROS[pad_values]
    tail = _ZEROS[-(at + pad_values + 8 * size) % 4] + _U32.pack(block)
    length = len(fixed) + 8 * size + len(tail) + block
    # Rows start 4 bytes into 8-byte aligned lines: the values, 8-aligned after the 4-byte
    # encapsulation header, are then aligned for the copy.
    lines = np.empty((whole, 4 + length + (-(4 + length) % 8)), np.uint8)
    rows = lines[:, 4 : 4 + length]
    rows[:, : len(fixed)] = np.frombuffer(fixed, np.uint8)
    head = np.zeros(whole, _HEAD_ROW)
    head["start"], head["rate"], head["count"] = clock_start_ns, rate_hz, block
    head["first"] = first_index + block * np.arange(whole, dtype=np.uint64)
    rows[:, 4 : 4 + _HEAD.size] = head.view(np.uint8).reshape(whole, _HEAD.size)
    at = len(fixed)
    target = rows[:, at : at + 8 * size].view("<f8").reshape(whole, width, block)
    target[...] = values.reshape(width, whole, block).transpose(1, 0, 2)
    at += 8 * size
    rows[:, at : at + len(tail)] = np.frombuffer(tail, np.uint8)
    rows[:, at + len(tail) :] = np.asarray(valid, np.uint8).reshape(whole, block)
    return [row.tobytes() for row in rows]


_SEG_INTS = struct.Struct("<QQqqdd")
_F64 = struct.Struct("<d")


def _string_parts(parts: list[Any], at: int, text: str) -> int:
    """Append a CDR string at position `at` (after the encapsulation header); its end."""
    raw = text.encode()
    pad = -at % 4
    parts += [_ZEROS[pad], _U32.pack(len(raw) + 1), raw, b"\0"]
    return at + pad + 5 + len(raw)


def encode_segment(
    *,
    segment_id: str,
    kind: str,
    member: str,
    start_index: int,
    end_index: int,
    start_ns: int,
    end_ns: int,
    start_m: float,
    end_m: float,
    label: str,
    purity: float,
    params: str,
) -> bytes:
    """A Segment as little-endian CDR, byte for byte what rosbags would write (a tenth of
    its time: an ingest writes thousands of them)."""
    parts: list[Any] = [_CDR_LE]
    at = 0
    for text in (segment_id, kind, member):
        at = _string_parts(parts, at, text)
    pad = -at % 8
    parts += [_ZEROS[pad], _SEG_INTS.pack(start_index, end_index, start_ns, end_ns, start_m, end_m)]
    at = _string_parts(parts, at + pad + _SEG_INTS.size, label)
    pad = -at % 8
    parts += [_ZEROS[pad], _F64.pack(purity)]
    _string_parts(parts, at + pad + 8, params)
    return b"".join(parts)


_SEG_REST = struct.Struct("<d")


class SegmentEncoder:
    """`encode_segment` for many segments: the CDR around the numbers depends only on the
    id's length and the segment's kind, member, label and parameters, which repeat across a
    log's segments, so it is laid out once per combination and the numbers packed into it."""

    def __init__(self) -> None:
        self._layouts: dict[tuple[int, str, str, str, str], tuple[bytes, bytes, bytes]] = {}

    def _layout(self, key: tuple[int, str, str, str, str]) -> tuple[bytes, bytes, bytes]:
        """The CDR after the id, between the numbers and the purity, after the purity."""
        id_length, kind, member, label, params = key
        parts: list[Any] = []
        at = _string_parts(parts, 5 + id_length, kind)  # after the id's length, bytes and NUL
        at = _string_parts(parts, at, member)
        pad = -at % 8
        parts.append(_ZEROS[pad])
        after_id = b"".join(parts)
        parts = []
        at = _string_parts(parts, at + pad + _SEG_INTS.size, label)
        pad = -at % 8
        parts.append(_ZEROS[pad])
        before_purity = b"".join(parts)
        parts = []
        _string_parts(parts, at + pad + 8, params)
        return after_id, before_purity, b"".join(parts)

    def encode(
        self,
        *,
        segment_id: str,
        kind: str,
        member: str,
        label: str,
        params: str,
        numbers: tuple[int, int, int, int, float, float],
        purity: float,
    ) -> bytes:
        """The Segment: its id, strings, (start_index, end_index, start_ns, end_ns, start_m,
        end_m) and purity, byte for byte `encode_segment`'s."""
        raw = segment_id.encode()
        key = (len(raw), kind, member, label, params)
        layout = self._layouts.get(key)
        if layout is None:
            layout = self._layouts[key] = self._layout(key)
        after_id, before_purity, after_purity = layout
        return b"".join(
            (
                _CDR_LE,
                _U32.pack(len(raw) + 1),
                raw,
                b"\0",
                after_id,
                _SEG_INTS.pack(*numbers),
                before_purity,
                _SEG_REST.pack(purity),
                after_purity,
            )
        )
