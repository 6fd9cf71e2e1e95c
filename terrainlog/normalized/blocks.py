"""Decoding SampleBlock messages straight from their CDR bytes.

rosbags decodes any schema; this decoder knows the one layout of terrainlog_msgs/msg/SampleBlock
and turns a message into numpy views without building Python objects, which is what makes the
training read path fast. It is used only when the file's schema is exactly the one in
`schemas/`; a test checks it against rosbags on every kind of block.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["BlockDecoder", "DecodedBlock", "decode_block"]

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
