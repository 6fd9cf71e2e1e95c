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

__all__ = ["BlockDecoder", "DecodedBlock", "decode_block", "encode_block", "encode_segment"]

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
