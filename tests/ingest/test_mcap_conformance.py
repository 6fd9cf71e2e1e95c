"""MCAP files of every layout the MCAP conformance suite covers, generated here with the
mcap writer (the official files are Git LFS objects a checkout does not hold): chunked or
not, each compression, summaries with or without repeated schemas and channels, statistics,
summary offsets and message indexes, and no summary at all. Every one reads to the same log.

Issue 24, point 8: files whose summary repeats the channels but not the schemas were refused
as "no schema", naming every topic as schemaless though each schema is in the data section.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from bags import write_mcap_cdr
from mcap.writer import CompressionType, IndexType

from terrainlog.ingest import discover, ingest
from terrainlog.profiles import load_profile
from terrainlog.store import Store


def _variants() -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for chunked, schemas, channels, stats in itertools.product([True, False], repeat=4):
        name = (
            f"{'chunked' if chunked else 'unchunked'}-"
            f"{'schemas' if schemas else 'noschemas'}-"
            f"{'channels' if channels else 'nochannels'}-"
            f"{'stats' if stats else 'nostats'}"
        )
        out[name] = {
            "use_chunking": chunked,
            "repeat_schemas": schemas,
            "repeat_channels": channels,
            "use_statistics": stats,
        }
    for compression in (CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD):
        out[f"chunked-{compression.name.lower()}-noschemas"] = {
            "compression": compression,
            "repeat_schemas": False,
            "chunk_size": 4096,  # many chunks
        }
    out["chunked-noindex-noschemas"] = {"index_types": IndexType.NONE, "repeat_schemas": False}
    out["nosummaryoffsets-noschemas"] = {"use_summary_offsets": False, "repeat_schemas": False}
    out["nosummary"] = {
        "repeat_schemas": False,
        "repeat_channels": False,
        "use_statistics": False,
        "use_summary_offsets": False,
        "index_types": IndexType.NONE,
    }
    return out


VARIANTS = _variants()


@pytest.fixture(scope="module")
def ingested(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("conformance")
    folder = root / "files"
    folder.mkdir()
    for name, options in VARIANTS.items():
        write_mcap_cdr(folder / f"{name}.mcap", **options)
    profile = load_profile("ros2-generic")
    store = Store.open(root / "store", create=True)
    outcomes = ingest(store, discover([folder], profile), profile)
    return {o.name: o for o in outcomes}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_every_layout_reads_to_the_same_log(ingested: dict[str, Any], name: str) -> None:
    outcome = ingested[name]
    assert outcome.status == "ingested", outcome.error
    base = ingested["chunked-schemas-channels-stats"]
    assert outcome.channels == base.channels
    assert outcome.samples == base.samples and outcome.source_samples == base.source_samples


def test_a_schema_in_neither_summary_nor_data_is_named_as_such(tmp_path: Path) -> None:
    """When the schema truly is missing, the error says where it was looked for."""
    from mcap.writer import Writer

    path = tmp_path / "lost.mcap"
    with path.open("wb") as f:
        writer = Writer(f, use_chunking=False)
        writer.start(profile="ros2", library="terrainlog-tests")
        channel = writer.register_channel("/imu/data", "cdr", 7)  # schema 7 never written
        writer.add_message(channel, 1, b"\x00\x01\x00\x00", 1, 0)
        writer.finish()
    profile = load_profile("ros2-generic")
    store = Store.open(tmp_path / "store", create=True)
    (outcome,) = ingest(store, discover([path], profile), profile)
    assert outcome.status == "failed"
    assert "/imu/data (no schema, 1 messages)" in (outcome.error or ""), outcome.error
    assert "unexpected" not in (outcome.error or "")
