"""terrainlog's own SampleBlock decoder agrees with rosbags on any block; blocks encoded at
once are the blocks encoded one by one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from terrainlog.channels import SAMPLE_BLOCK_TYPE
from terrainlog.normalized.blocks import BlockDecoder, decode_block, encode_block, encode_blocks
from terrainlog.normalized.format import block_typestore

NAME = st.text(alphabet="abcdefghijklmnopqrstuvwxyz._0123456789", min_size=1, max_size=30)


@settings(max_examples=150, deadline=None)
@given(
    fields=st.lists(NAME, min_size=1, max_size=12),
    count=st.integers(1, 300),
    first=st.integers(0, 2**40),
    start=st.integers(-(2**62), 2**62),
    seed=st.integers(0, 1000),
)
def test_decoder_matches_rosbags(
    fields: list[str], count: int, first: int, start: int, seed: int
) -> None:
    store = block_typestore()
    rng = np.random.default_rng(seed)
    msg = store.types[SAMPLE_BLOCK_TYPE](
        clock_start_ns=start,
        rate_hz=float(rng.uniform(1, 1000)),
        first_index=first,
        sample_count=count,
        fields=fields,
        units=["m/s^2"] * len(fields),
        values=rng.normal(size=len(fields) * count),
        valid=rng.integers(0, 2, count, np.uint8),
    )
    data = bytes(store.serialize_cdr(msg, SAMPLE_BLOCK_TYPE))
    reference = store.deserialize_cdr(data, SAMPLE_BLOCK_TYPE)
    decoder = BlockDecoder()
    for _ in range(2):  # the second decode takes the cached field list
        block = decoder.decode(data)
        assert block.fields == list(reference.fields)
        assert (block.first_index, block.sample_count) == (first, count)
        np.testing.assert_array_equal(block.values.ravel(), reference.values)
        np.testing.assert_array_equal(block.valid, reference.valid)


@settings(max_examples=100, deadline=None)
@given(
    fields=st.lists(NAME, min_size=1, max_size=8),
    count=st.integers(1, 200),
    first=st.integers(0, 2**40),
    seed=st.integers(0, 1000),
)
def test_encoder_writes_what_rosbags_writes(
    fields: list[str], count: int, first: int, seed: int
) -> None:
    store = block_typestore()
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(len(fields), count))
    valid = rng.integers(0, 2, count, np.uint8)
    units = [f"u{i}" * (i % 3 + 1) for i in range(len(fields))]
    msg = store.types[SAMPLE_BLOCK_TYPE](
        clock_start_ns=-7,
        rate_hz=123.5,
        first_index=first,
        sample_count=count,
        fields=fields,
        units=units,
        values=values.ravel(),
        valid=valid,
    )
    expected = bytes(store.serialize_cdr(msg, SAMPLE_BLOCK_TYPE))
    assert (
        encode_block(
            values,
            valid,
            clock_start_ns=-7,
            rate_hz=123.5,
            first_index=first,
            fields=tuple(fields),
            units=tuple(units),
        )
        == expected
    )


@pytest.mark.parametrize(
    ("width", "block", "n"), [(0, 100, 250), (1, 7, 70), (3, 100, 999), (10, 200, 1000), (2, 1, 5)]
)
def test_blocks_encoded_at_once_equal_blocks_encoded_one_by_one(
    width: int, block: int, n: int
) -> None:
    rng = np.random.default_rng(width * 1000 + n)
    fields = tuple(f"field_{i}.{'x' * i}" for i in range(width))
    units = tuple("m/s" if i % 2 else "" for i in range(width))
    values = rng.standard_normal((width, n + 4))[:, 2 : 2 + n]  # a strided view, as ingest has
    valid = (rng.random(n) > 0.3).astype(np.uint8)
    head = {"clock_start_ns": 1_700_000_000_123_456_789, "rate_hz": 199.5, "fields": fields}
    got = encode_blocks(values, valid, first_index=40_000, block=block, units=units, **head)
    want = [
        encode_block(
            values[:, i : i + block],
            valid[i : i + block],
            first_index=40_000 + i,
            units=units,
            **head,
        )
        for i in range(0, n, block)
    ]
    assert got == want
    decoded = decode_block(got[-1])
    assert decoded.first_index == 40_000 + block * (len(want) - 1)
    np.testing.assert_array_equal(decoded.values, values[:, block * (len(want) - 1) :])
