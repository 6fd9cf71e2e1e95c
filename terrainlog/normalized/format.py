"""Constants and the typestore of the normalised MCAP format."""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING

from terrainlog.channels import SAMPLE_BLOCK_TYPE, SEGMENT_TYPE, schema_text

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "FORMAT_VERSION",
    "META_CHANNELS",
    "META_LOG",
    "META_RESAMPLE",
    "META_SOURCE",
    "PROFILE_ATTACHMENT",
    "SAMPLE_BLOCK_TYPE",
    "SEGMENTS_TOPIC",
    "SEGMENT_TYPE",
    "TOPIC_PREFIX",
    "VIEWER_PREFIX",
    "block_typestore",
    "topic_of",
]

FORMAT_VERSION = "1"
TOPIC_PREFIX = "/terrainlog/"
VIEWER_PREFIX = "/viewer/"
SEGMENTS_TOPIC = "/terrainlog/segments"
META_LOG = "terrainlog"
META_SOURCE = "terrainlog.source"
META_RESAMPLE = "terrainlog.resample"
META_CHANNELS = "terrainlog.channels"
PROFILE_ATTACHMENT = "profile.yaml"


def topic_of(channel: str) -> str:
    return f"{TOPIC_PREFIX}{channel}"


@cache
def block_typestore() -> Typestore:
    """ROS 2 typestore with terrainlog's messages added (for writing and for viewer topics)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # 40 ms: when used

    store = get_typestore(Stores.ROS2_HUMBLE)
    for name in (SAMPLE_BLOCK_TYPE, SEGMENT_TYPE):
        store.register(get_types_from_msg(schema_text(name), name))
    return store
