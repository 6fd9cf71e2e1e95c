"""Reads through the chunk and message indexes (normalized/chunks.py): the same samples as the
`mcap` reader gives, only the chunks a window overlaps are read, a damaged index or chunk is
an error naming the file."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from terrainlog.errors import SourceError
from terrainlog.normalized import NormalizedLog
from terrainlog.normalized.chunks import indexed_messages, read_summary
from terrainlog.normalized.writer import ChannelLayout, NormalizedWriter

RATE = 200.0
SECONDS = 900
LAYOUTS = [
    ChannelLayout("imu", ["a.x", "a.y", "a.z"], ["m/s^2"] * 3, "linear"),
    ChannelLayout("wheels", ["left.speed"], ["m/s"], "linear"),
]


def _write_log(path: Path) -> dict[str, np.ndarray]:
    """A 900 s log of two channels in blocks of one second (several 1 MiB chunks), with
    invalid stretches, and ingest-style segment messages spanning the whole log at the end."""
    rng = np.random.default_rng(3)
    n = int(RATE * SECONDS)
    truth = {layout.name: rng.standard_normal((len(layout.fields), n)) for layout in LAYOUTS}
    valid = (np.arange(n) % 997 > 20).astype(np.uint8)
    with NormalizedWriter(
        path, clock_start_ns=5_000_000_000, rate_hz=RATE, layouts=list(LAYOUTS), profile_text="x"
    ) as writer:
        block = int(RATE)
        for first in range(0, n, block):
            for name, values in truth.items():
                writer.add_block(
                    name, first, values[:, first : first + block], valid[first:][:block]
                )
        writer.add_segments([_segment(k, writer.time_of(k * 512)) for k in range(n // 512)])
        writer.metadata["terrainlog.resample"] = {
            "clock_start_ns": "5000000000",
            "rate_hz": str(RATE),
            "sample_count": str(n),
            "block_samples": str(block),
        }
    truth["valid"] = valid.astype(bool)
    return truth


def _segment(k: int, start_ns: int) -> dict[str, Any]:
    return {
        "segment_id": f"s{k}",
        "kind": "window",
        "member": "",
        "start_index": k * 512,
        "end_index": (k + 1) * 512,
        "start_ns": start_ns,
        "end_ns": start_ns + 2_560_000_000,
        "start_m": None,
        "end_m": None,
        "label": "ice",
        "purity": 1.0,
        "params": "{}",
    }


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    path = tmp_path_factory.mktemp("chunks") / "log.mcap"
    return path, _write_log(path)


def _without_message_indexes(source: Path, target: Path) -> None:
    """The same messages and metadata, rewritten without message indexes (the `mcap`
    reader's path)."""
    with source.open("rb") as f, target.open("wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(
            out, compression=CompressionType.LZ4, index_types=IndexType.ALL & ~IndexType.MESSAGE
        )
        writer.start(profile="ros2", library="test")
        schemas = {
            k: writer.register_schema(s.name, s.encoding, s.data)
            for k, s in summary.schemas.items()
        }
        channels = {
            k: writer.register_channel(
                c.topic, c.message_encoding, schemas[c.schema_id], c.metadata
            )
            for k, c in summary.channels.items()
        }
        for _s, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time
            )
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()


def test_window_reads_equal_the_truth_and_the_mcap_readers(
    written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    path, truth = written
    plain = tmp_path / "no-message-index.mcap"
    _without_message_indexes(path, plain)
    n = int(RATE * SECONDS)
    windows = [(0, n), (0, 1), (199, 201), (200, 400), (12_345, 12_345 + 712), (n - 7, n)]
    with NormalizedLog(path) as fast, NormalizedLog(plain) as slow:
        with plain.open("rb") as f:
            summary = make_reader(f).get_summary()
            assert summary is not None
            assert indexed_messages(f, summary, {1}) is None  # no message index: mcap's path
        for start, stop in windows:
            got = fast.read_many({"imu": None, "wheels": ["left.speed"]}, start, stop)
            other = slow.read_many({"imu": None, "wheels": ["left.speed"]}, start, stop)
            for name in ("imu", "wheels"):
                np.testing.assert_array_equal(got[name].values, truth[name][:, start:stop])
                np.testing.assert_array_equal(got[name].valid, truth["valid"][start:stop])
                np.testing.assert_array_equal(got[name].values, other[name].values)
        one = fast.read("imu", ["a.z"], 5000, 5600)
        np.testing.assert_array_equal(one.values[0], truth["imu"][2, 5000:5600])


class _CountingFile:
    """A file handle that counts the bytes read through it."""

    def __init__(self, handle: IO[bytes]) -> None:
        self.handle, self.read_bytes = handle, 0

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.handle.seek(offset, whence)

    def read(self, size: int = -1) -> bytes:
        data = self.handle.read(size)
        self.read_bytes += len(data)
        return data


def test_a_window_reads_only_the_chunk_that_holds_it(
    written: tuple[Path, dict[str, np.ndarray]],
) -> None:
    path, _truth = written
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        assert len(summary.chunk_indexes) >= 4
        last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        # the segment messages at the end make the last chunk span the whole log
        assert last.message_end_time - last.message_start_time > 0.9 * SECONDS * 1e9
        imu = next(k for k, c in summary.channels.items() if c.topic == "/terrainlog/imu")
        counting = _CountingFile(f)
        begin = 5_000_000_000 + 200 * 1_000_000_000
        messages = indexed_messages(counting, summary, {imu}, begin, begin + 500_000_000)  # type: ignore[arg-type]
        assert messages is not None
        assert len(list(messages)) == 1  # the block of second 200
        largest = max(c.chunk_length for c in summary.chunk_indexes)
        indexes = sum(c.message_index_length for c in summary.chunk_indexes)
        # that block's chunk and some message indexes: not the last chunk as well
        assert counting.read_bytes <= largest + indexes < path.stat().st_size / 2


def test_the_summary_parsed_here_is_the_mcap_readers(
    written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    path, _truth = written
    old = Path(__file__).parents[1] / "data" / "normalized" / "format-1-sandy-loam-00.mcap"
    for source in (path, old):
        with source.open("rb") as f:
            ours = read_summary(f)
            f.seek(0)
            theirs = make_reader(f).get_summary()
        assert ours is not None and theirs is not None
        for part in ("schemas", "channels", "chunk_indexes", "metadata_indexes", "statistics"):
            assert getattr(ours, part) == getattr(theirs, part)
        assert ours.attachment_indexes == theirs.attachment_indexes
    bad = tmp_path / "bad-summary.mcap"
    chunk = max(_first_chunk(path).message_index_offsets.values())  # any byte past the data
    raw = path.read_bytes()
    at = raw.rindex(b"/terrainlog/imu")  # the imu channel record in the summary section
    assert at > chunk
    _damaged(path, bad, at + 12, b"X")
    with bad.open("rb") as f:
        assert read_summary(f) is None  # the summary CRC fails: the mcap reader reads it


def _damaged(source: Path, target: Path, at: int, data: bytes) -> None:
    raw = bytearray(source.read_bytes())
    raw[at : at + len(data)] = data
    target.write_bytes(bytes(raw))


def _first_chunk(path: Path) -> Any:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        return min(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def test_a_damaged_message_index_is_an_error_naming_the_file(
    written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    path, _truth = written
    chunk = _first_chunk(path)
    index_at = min(chunk.message_index_offsets.values())
    bad = tmp_path / "bad-index.mcap"
    # the first entry's offset (after opcode, length, channel and the entries' length)
    _damaged(path, bad, index_at + 1 + 8 + 2 + 4 + 8, struct.pack("<Q", 3))
    with NormalizedLog(bad) as log, pytest.raises(SourceError, match="bad-index.mcap.*damaged"):
        log.read_many({"imu": None, "wheels": None}, 0, 100)


def test_a_damaged_chunk_is_an_error_naming_the_file(
    written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    path, _truth = written
    chunk = _first_chunk(path)
    bad = tmp_path / "bad-chunk.mcap"
    _damaged(path, bad, chunk.chunk_start_offset + chunk.chunk_length - 100, b"\xff" * 8)
    with NormalizedLog(bad) as log, pytest.raises(SourceError, match="bad-chunk.mcap.*damaged"):
        log.read_many({"imu": None}, 0, 100)
