"""`BatchWriter.add_messages` writes the file `add_message` per message writes, byte for byte:
records, chunk boundaries (falling inside a batch), message indexes, statistics, summary."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from terrainlog.normalized.writer import BatchWriter

Batch = tuple[int, list[int], list[bytes]]


def _batches(seed: int) -> list[Batch]:
    """Messages of three channels in batches of 1 to 300, sizes 0 to 3000 bytes, times that
    mostly rise and sometimes step back (the segments' order is not the blocks')."""
    rng = np.random.default_rng(seed)
    out, t = [], 1_700_000_000_000_000_000
    for _ in range(16):
        channel = int(rng.integers(1, 4))
        count = int(rng.integers(1, 300))
        stamps = (t + np.cumsum(rng.integers(-3, 1000, count))).tolist()
        t = max(stamps)
        datas = [rng.bytes(int(rng.integers(0, 3000))) for _ in range(count)]
        out.append((channel, stamps, datas))
    return out


def _write(writer: Writer, batches: list[Batch], batched: bool) -> None:
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema(name="s", encoding="ros2msg", data=b"int8 x\n")
    for k in range(3):
        writer.register_channel(topic=f"/c{k}", message_encoding="cdr", schema_id=schema)
    for channel, stamps, datas in batches:
        if batched:
            assert isinstance(writer, BatchWriter)
            writer.add_messages(channel, stamps, datas)
        else:
            for stamp, data in zip(stamps, datas, strict=True):
                writer.add_message(
                    channel_id=channel, log_time=stamp, data=data, publish_time=stamp
                )
    writer.add_metadata(name="m", data={"k": "v"})
    writer.add_attachment(create_time=1, log_time=1, name="a", media_type="text/plain", data=b"x")
    writer.finish()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("chunk_size", [1 << 12, 1 << 16, 1 << 20])
@pytest.mark.parametrize("fast", [True, False], ids=["batched", "fallback"])
def test_batches_write_the_same_bytes_as_single_messages(chunk_size: int, fast: bool) -> None:
    batches = _batches(seed=chunk_size)
    one, many = io.BytesIO(), io.BytesIO()
    _write(Writer(one, compression=CompressionType.LZ4, chunk_size=chunk_size), batches, False)
    batch_writer = BatchWriter(many, compression=CompressionType.LZ4, chunk_size=chunk_size)
    assert batch_writer._fast  # this mcap version's writer has the state the fast path uses
    batch_writer._fast = fast
    _write(batch_writer, batches, True)
    assert many.getvalue() == one.getvalue()
    summary = make_reader(io.BytesIO(many.getvalue())).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(b[1]) for b in batches)
    assert len(summary.chunk_indexes) > (1 if chunk_size < 1 << 20 else 0)
