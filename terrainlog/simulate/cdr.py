"""Vectorised CDR serialisation of fixed-layout ROS 2 messages.

A topic of the simulator always sends the same frame id, the same joint names and the same
covariances, so every message of it has the same byte layout: only the numbers change.
`Encoder` has rosbags serialise one message in which every changing number holds a unique
sentinel, finds where each sentinel landed, and from then on writes whole chunks of messages
at once through a numpy structured array over a copy of that template. rosbags decides the
layout (alignment, string and sequence lengths), so the bytes are exactly what it would
write message by message, only much faster.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

__all__ = ["Encoder", "build_message"]

DTYPES: dict[str, str] = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}

Values = Mapping[str, Any]  # dotted path (with [i] for array elements) -> value


def build_message(store: Typestore, msgtype: str, values: Values, prefix: str = "") -> Any:
    """A message of `msgtype` whose fields come from `values`; absent fields are zero or empty.

    Array elements are addressed as `path[i]`; a sequence is given whole (a list) at its path.
    """
    _consts, fields = store.fielddefs[msgtype]
    kwargs: dict[str, Any] = {}
    for name, (node, spec) in fields:
        path = f"{prefix}{name}"
        desc: Any = spec
        if node == Nodetype.NAME:
            kwargs[name] = build_message(store, str(desc), values, f"{path}.")
        elif node == Nodetype.BASE:
            kwargs[name] = _scalar(desc[0], values.get(path))
        elif node == Nodetype.ARRAY:
            (_inner, (typ, *_rest)), count = desc
            kwargs[name] = np.array(
                [values.get(f"{path}[{i}]", 0) for i in range(count)], dtype=DTYPES[typ]
            )
        elif node == Nodetype.SEQUENCE:
            (_inner, (typ, *_rest)), _bound = desc
            seq = list(values.get(path, []))
            kwargs[name] = [str(v) for v in seq] if typ == "string" else np.array(seq, DTYPES[typ])
        else:  # pragma: no cover - the simulator's types have no other kinds
            raise TypeError(f"{msgtype}.{name}: unsupported field kind {node}")
    return store.types[msgtype](**kwargs)


def _scalar(typ: str, value: Any) -> Any:
    if typ == "string":
        return "" if value is None else str(value)
    if value is None:
        return 0.0 if typ.startswith("float") else 0
    return float(value) if typ.startswith("float") else int(value)


def _sentinel(index: int, size: int) -> bytes:
    """Bytes that occur nowhere else in a message: a marker around the field's number."""
    if size == 8:
        return b"\xa5\x5a" + index.to_bytes(4, "little") + b"\x5a\x25"
    if size == 4:
        return b"\xc3" + index.to_bytes(2, "little") + b"\x3c"
    raise ValueError(f"no sentinel for {size}-byte fields")


class Encoder:
    """Serialises chunks of one message type with a fixed layout.

    `fixed` gives the values that never change (frame id, names, covariances); `varying`
    names the numeric fields that `encode` fills, as `(path, type)` with a ROS base type.
    A sequence field given in `fixed` as a list of length n may have its elements varied as
    `path[i]`. One-byte fields (bool, uint8, …) are placed by serialising the message once
    more with that field set to 1: the one byte that changes is its place.
    """

    def __init__(
        self,
        store: Typestore,
        msgtype: str,
        fixed: Values,
        varying: Sequence[tuple[str, str]],
    ) -> None:
        self.msgtype = msgtype
        self.fields = [path for path, _ in varying]
        probe: dict[str, Any] = dict(fixed)
        sentinels: list[bytes] = []
        for i, (path, typ) in enumerate(varying):
            size = np.dtype(DTYPES[typ]).itemsize
            if size == 1:
                probe[path] = 0
                sentinels.append(b"")
                continue
            raw = _sentinel(i, size)
            sentinels.append(raw)
            value = np.frombuffer(raw, dtype=DTYPES[typ])[0].item()
            m = re.fullmatch(r"(.+)\[(\d+)\]", path)
            if m and isinstance(probe.get(m[1]), list):
                seq = list(probe[m[1]])
                seq[int(m[2])] = value
                probe[m[1]] = seq
            else:
                probe[path] = value
        data = bytes(store.serialize_cdr(build_message(store, msgtype, probe), msgtype))
        names, formats, offsets = [], [], []
        template = bytearray(data)
        for i, ((path, typ), raw) in enumerate(zip(varying, sentinels, strict=True)):
            at = self._byte_of(store, msgtype, probe, path, data) if not raw else data.find(raw)
            if at < 0 or (raw and data.find(raw, at + 1) >= 0):
                raise ValueError(f"{msgtype}: cannot place field {path} in the serialised form")
            template[at : at + len(raw)] = bytes(len(raw))
            names.append(f"f{i}")
            formats.append(DTYPES[typ])
            offsets.append(at)
        self.size = len(data)
        self.template = np.frombuffer(bytes(template), dtype=np.uint8)
        self.dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size}
        )

    @staticmethod
    def _byte_of(store: Typestore, msgtype: str, probe: Values, path: str, data: bytes) -> int:
        """Where a one-byte field lies: the only byte that changes when it is set to 1."""
        other = bytes(
            store.serialize_cdr(build_message(store, msgtype, {**probe, path: 1}), msgtype)
        )
        changed = [k for k, (a, b) in enumerate(zip(data, other, strict=False)) if a != b]
        if len(other) != len(data) or len(changed) != 1:
            return -1
        return changed[0]

    def encode(self, columns: Mapping[str, npt.ArrayLike], count: int) -> npt.NDArray[np.uint8]:
        """`count` messages, as one flat byte array (message i at [i*size, (i+1)*size))."""
        missing = [f for f in self.fields if f not in columns]
        if missing:
            raise KeyError(f"{self.msgtype}: no values for {', '.join(missing)}")
        raw = np.tile(self.template, count)
        table = raw.view(self.dtype)
        for i, path in enumerate(self.fields):
            table[f"f{i}"] = columns[path]
        return raw
