"""Reading normalised MCAP back: metadata, and channels as (fields, samples) arrays.

Blocks are decoded with rosbags from the schema stored in the file itself, so a file written
by another terrainlog version still reads as long as its schema does.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import numpy.typing as npt
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from terrainlog.channels import schema_text as schema_text_of
from terrainlog.errors import SourceError
from terrainlog.normalized.blocks import BlockDecoder
from terrainlog.normalized.cache import CachedChannel, CachedLog, build_cache, load_cache
from terrainlog.normalized.chunks import indexed_messages, read_summary
from terrainlog.normalized.format import (
    META_CHANNELS,
    META_RESAMPLE,
    PROFILE_ATTACHMENT,
    SAMPLE_BLOCK_TYPE,
    topic_of,
)

__all__ = ["ChannelInfo", "NormalizedLog", "Samples"]


@dataclass(frozen=True)
class ChannelInfo:
    name: str
    fields: list[str]
    units: list[str]
    method: str


@dataclass
class Samples:
    """Clock samples first_index.. of some fields of one channel."""

    channel: str
    fields: list[str]
    first_index: int
    values: npt.NDArray[np.float64]  # (fields, samples)
    valid: npt.NDArray[np.bool_]  # (samples,)


class NormalizedLog:
    """One normalised MCAP file; CRCs are validated on every read.

    Use it as a context manager (`with NormalizedLog(path) as log:`), or call its methods
    directly: the file is then opened on first use and closed by `close()` (or when the object
    is collected).
    """

    def __init__(self, path: str | Path, *, columnar: tuple[Path, str] | None = None) -> None:
        """`columnar` (cache folder, the object's sha256): serve reads from the file's
        columnar cache (cache.py), building it on the first read where it is missing."""
        self.path = Path(path)
        self._columnar = columnar
        self._cached: CachedLog | None = None
        self._file: IO[bytes] | None = None
        self._metadata: dict[str, dict[str, str]] = {}
        self._attachments: dict[str, bytes] = {}
        self._channels: dict[str, ChannelInfo] = {}
        self._clock_start_ns = 0
        self._rate_hz = 0.0
        self._sample_count = 0

    def __enter__(self) -> NormalizedLog:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    def open(self) -> NormalizedLog:
        """Read the file's summary and metadata (once): from its columnar cache where it has
        a whole one (the MCAP file is then opened only for attachments or an uncached read),
        else from the file itself."""
        if self._file is not None or self._cached is not None:
            return self
        if self._columnar is not None:
            self._cached = load_cache(self._columnar[0], self.path, self._columnar[1])
            if self._cached is not None:
                self._apply_metadata(self._cached.metadata)
                return self
        return self._open_file()

    def _open_file(self) -> NormalizedLog:
        """Open the MCAP file and read its summary, metadata and attachments (once)."""
        if self._file is not None:
            return self
        try:
            handle = self.path.open("rb")
        except OSError as exc:
            raise SourceError(self.path, f"cannot open the normalised MCAP: {exc}") from exc
        try:
            self._load(handle)
        except McapError as exc:
            handle.close()
            raise SourceError(self.path, f"not a readable MCAP file: {exc}") from exc
        except Exception:
            handle.close()
            raise
        self._file = handle
        return self

    def close(self) -> None:
        self._cached = None  # unmaps the cache's data file once no view of it is left
        handle, self._file = getattr(self, "_file", None), None
        if handle is not None:
            handle.close()

    def _load(self, handle: IO[bytes]) -> None:
        self._reader = make_reader(handle, validate_crcs=True)
        # The summary parsed fast (chunks.py) becomes the seeking reader's cached one, so its
        # metadata and attachment reads do not parse it again; the reader parses it otherwise.
        summary = read_summary(handle)
        if summary is not None and hasattr(self._reader, "_summary"):
            vars(self._reader)["_summary"] = summary
        else:
            summary = self._reader.get_summary()
        if summary is None:
            raise SourceError(self.path, "normalised MCAP has no summary section")
        self._metadata = {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
        self._attachments = {a.name: a.data for a in self._reader.iter_attachments()}
        self._summary = summary
        block_schema = next(
            (
                s.data.decode()
                for s in summary.schemas.values()
                if s.encoding == "ros2msg" and s.name == SAMPLE_BLOCK_TYPE
            ),
            None,
        )
        self._decode = _decoder_for(block_schema)
        self._apply_metadata(self._metadata)

    def _apply_metadata(self, metadata: dict[str, dict[str, str]]) -> None:
        """The channels and the clock, as the metadata records give them."""
        self._metadata = metadata
        self._channels = {}
        for name, raw in self._metadata.get(META_CHANNELS, {}).items():
            layout = json.loads(raw)
            self._channels[name] = ChannelInfo(
                name, layout["fields"], layout["units"], layout["method"]
            )
        resample = self._metadata.get(META_RESAMPLE, {})
        self._clock_start_ns = int(resample.get("clock_start_ns", 0))
        self._rate_hz = float(resample.get("rate_hz", 0.0))
        self._sample_count = int(resample.get("sample_count", 0))

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        return self.open()._metadata

    @property
    def attachments(self) -> dict[str, bytes]:
        return self._open_file()._attachments

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        return self.open()._channels

    @property
    def clock_start_ns(self) -> int:
        return self.open()._clock_start_ns

    @property
    def rate_hz(self) -> float:
        return self.open()._rate_hz

    @property
    def sample_count(self) -> int:
        return self.open()._sample_count

    @property
    def profile_text(self) -> str:
        return self.attachments[PROFILE_ATTACHMENT].decode()

    def resample_info(self) -> dict[str, Any]:
        raw = self.metadata.get(META_RESAMPLE, {})
        return {k: json.loads(v) for k, v in raw.items()}

    def times_ns(self, first: int = 0, stop: int | None = None) -> npt.NDArray[np.int64]:
        stop = self.sample_count if stop is None else stop
        offsets = np.round(np.arange(first, stop, dtype=np.float64) * (1e9 / self.rate_hz))
        return self.clock_start_ns + offsets.astype(np.int64)

    def _time_of(self, index: int) -> int:
        return self.clock_start_ns + round(index * 1e9 / self.rate_hz)

    def _blocks(
        self, channels: list[str], begin: int | None, end: int | None
    ) -> Iterator[tuple[str, Any]]:
        """Decoded blocks of `channels`, in file order (blocks know their own place): through
        the file's chunk and message indexes (chunks.py), or the `mcap` reader without them."""
        topics = {topic_of(c): c for c in channels}
        self._open_file()
        assert self._file is not None
        by_id = {i: topics[c.topic] for i, c in self._summary.channels.items() if c.topic in topics}
        try:
            indexed = indexed_messages(self._file, self._summary, set(by_id), begin, end)
            if indexed is not None:
                for channel_id, data in indexed:
                    yield by_id[channel_id], self._decode(data)
                return
            for _schema, ch, message in self._reader.iter_messages(
                topics=list(topics), starting_at=begin, ending_before=end, log_time_order=False
            ):
                yield topics[ch.topic], self._decode(message.data)
        except Exception as exc:  # CRC mismatch, bad compression, cut records, bad indexes
            raise SourceError(
                self.path, f"normalised MCAP is damaged: {type(exc).__name__}: {exc}"
            ) from exc

    def _check(self, channel: str, fields: list[str] | None) -> tuple[list[str], list[int]]:
        if channel not in self.channels:
            raise KeyError(
                f"{self.path}: no channel {channel!r}; it holds: {', '.join(self.channels)}"
            )
        info = self.channels[channel]
        wanted = list(info.fields) if fields is None else list(fields)
        missing = [f for f in wanted if f not in info.fields]
        if missing:
            raise KeyError(
                f"{self.path}: channel {channel} has no field {missing[0]!r}; "
                f"it has: {', '.join(info.fields)}"
            )
        return wanted, [info.fields.index(f) for f in wanted]

    def read(
        self,
        channel: str,
        fields: list[str] | None = None,
        start: int = 0,
        stop: int | None = None,
    ) -> Samples:
        """Clock samples start..stop of `channel` (all its fields unless `fields` names some)."""
        return self.read_many({channel: fields}, start, stop)[channel]

    def read_all(self) -> dict[str, Samples]:
        """Every channel, whole, in one pass over the file."""
        return self.read_many(dict.fromkeys(self.channels))

    def read_many(
        self,
        channels: dict[str, list[str] | None],
        start: int = 0,
        stop: int | None = None,
        *,
        copy: bool = True,
    ) -> dict[str, Samples]:
        """Samples start..stop of several channels ({channel: fields or None}), in one pass.
        `copy` False: reads served by the columnar cache may be read-only views of it."""
        cached = self._columns()
        if cached is not None and all(c in cached.channels for c in channels):
            return self._from_cache(cached.channels, channels, start, stop, copy)
        return self._read_file(channels, start, stop)

    def _columns(self) -> CachedLog | None:
        """The columnar cache (built now if missing or torn); None without one."""
        self.open()
        if self._columnar is None or self._cached is not None:
            return self._cached
        folder, sha = self._columnar
        shutil.rmtree(folder, ignore_errors=True)  # torn or stale: built again
        decoded = self._read_file(dict.fromkeys(self.channels))
        arrays = {n: (s.fields, s.values, s.valid) for n, s in decoded.items()}
        try:
            build_cache(folder, self.path, sha, self._metadata, arrays)
        except OSError:  # a store this process cannot write: read the file instead
            self._columnar = None
            return None
        self._cached = load_cache(folder, self.path, sha)
        return self._cached

    def _from_cache(
        self,
        cached: dict[str, CachedChannel],
        channels: dict[str, list[str] | None],
        start: int,
        stop: int | None,
        copy: bool = True,
    ) -> dict[str, Samples]:
        stop = self.sample_count if stop is None else min(stop, self.sample_count)
        start = min(max(start, 0), stop)
        keep = np.array if copy else np.asarray
        out: dict[str, Samples] = {}
        for channel, fields in channels.items():
            wanted, _index = self._check(channel, fields)
            column = cached[channel]
            rows = [column.fields.index(f) for f in wanted]
            whole = rows == list(range(len(column.fields)))
            values = column.values[:, start:stop] if whole else column.values[rows, start:stop]
            out[channel] = Samples(
                channel, wanted, start, keep(values), keep(column.valid[start:stop])
            )
        return out

    def _read_file(
        self,
        channels: dict[str, list[str] | None],
        start: int = 0,
        stop: int | None = None,
    ) -> dict[str, Samples]:
        stop = self.sample_count if stop is None else min(stop, self.sample_count)
        n = max(stop - start, 0)
        out: dict[str, Samples] = {}
        rows: dict[str, list[int] | None] = {}
        for channel, fields in channels.items():
            wanted, index = self._check(channel, fields)
            whole = index == list(range(len(self.channels[channel].fields)))
            rows[channel] = None if whole else index
            out[channel] = Samples(
                channel, wanted, start, np.full((len(index), n), np.nan), np.zeros(n, dtype=bool)
            )
        if n == 0:
            return out
        whole_log = start == 0 and stop == self.sample_count
        # A block starting before `start` may still hold samples of it: look back by the
        # block length recorded at write time.
        lookback = int(self.resample_info().get("block_samples", 0))
        begin = None if whole_log else self._time_of(max(start - lookback, 0))
        end = None if whole_log else self._time_of(stop)
        for channel, block in self._blocks(list(channels), begin, end):
            first, count = int(block.first_index), int(block.sample_count)
            lo, hi = max(first, start), min(first + count, stop)
            if lo >= hi:
                continue
            table = block.values.reshape(len(block.fields), count)
            pick = rows[channel]
            part = (
                table[:, lo - first : hi - first]
                if pick is None
                else table[pick, lo - first : hi - first]
            )
            target = out[channel]
            target.values[:, lo - start : hi - start] = part
            target.valid[lo - start : hi - start] = block.valid[lo - first : hi - first]
        return out


@lru_cache(maxsize=16)
def _decoder_for(schema_text: str | None) -> Callable[[bytes], Any]:
    """terrainlog's own fast decoder for its own schema; rosbags for any other text."""
    if schema_text is None:
        return _no_blocks
    if schema_text == schema_text_of(SAMPLE_BLOCK_TYPE):
        return BlockDecoder().decode
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema_text, SAMPLE_BLOCK_TYPE))
    return lambda data: store.deserialize_cdr(data, SAMPLE_BLOCK_TYPE)


def _no_blocks(data: bytes) -> Any:
    raise ValueError("the file has no SampleBlock schema")
