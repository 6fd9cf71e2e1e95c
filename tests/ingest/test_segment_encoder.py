"""`SegmentEncoder` lays out the CDR around a segment's numbers once per id length, kind,
member, label and parameters: the messages are `encode_segment`'s, byte for byte, for every
alignment those strings give."""

from __future__ import annotations

import itertools
import math

from terrainlog.normalized.blocks import SegmentEncoder, encode_segment


def test_the_encoder_writes_encode_segments_bytes() -> None:
    encoder = SegmentEncoder()
    strings = ["", "a", "ab", "abc", "abcd", "tarmac é", '{"kind":"window","length_s":2.56}']
    ids = ["0123456789abcdef", "x", "xyzzy"]
    count = 0
    for seg_id, kind, member, label, params in itertools.product(
        ids, ["patch", "contact"], strings[:5], strings, strings[3:]
    ):
        for k, (start_m, purity) in enumerate([(0.25, 1.0), (math.nan, math.nan)]):
            numbers = (k, k + 128, 1_700_000_000_000_000_000 + k, 2**62, start_m, 1e300)
            got = encoder.encode(
                segment_id=seg_id,
                kind=kind,
                member=member,
                label=label,
                params=params,
                numbers=numbers,
                purity=purity,
            )
            want = encode_segment(
                segment_id=seg_id,
                kind=kind,
                member=member,
                start_index=numbers[0],
                end_index=numbers[1],
                start_ns=numbers[2],
                end_ns=numbers[3],
                start_m=numbers[4],
                end_m=numbers[5],
                label=label,
                purity=purity,
                params=params,
            )
            assert got == want, (seg_id, kind, member, label, params)
            count += 1
    assert count == 3 * 2 * 5 * 7 * 4 * 2
