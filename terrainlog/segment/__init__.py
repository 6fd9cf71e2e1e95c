"""Segmentation: contact phases, distance patches and time windows, with stable ids."""

from terrainlog.segment.detectors import (
    SegmentationError,
    accel_sign_contacts,
    distance_patches,
    force_threshold_contacts,
    slip,
    time_windows,
    travelled_distance,
)
from terrainlog.segment.run import SegmentRow, distance_of, segment_id, segment_log
from terrainlog.segment.signals import ArraySignals, needed_channels
from terrainlog.segment.spec import (
    ContactSpec,
    PatchSpec,
    SegmentSpec,
    SpecError,
    WindowSpec,
    canonical_json,
    parse_spec,
)

__all__ = [
    "ArraySignals",
    "ContactSpec",
    "PatchSpec",
    "SegmentRow",
    "SegmentSpec",
    "SegmentationError",
    "SpecError",
    "WindowSpec",
    "accel_sign_contacts",
    "canonical_json",
    "distance_of",
    "distance_patches",
    "force_threshold_contacts",
    "needed_channels",
    "parse_spec",
    "segment_id",
    "segment_log",
    "slip",
    "time_windows",
    "travelled_distance",
]
