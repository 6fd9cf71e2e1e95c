"""Features of segments: X (segments, channels, samples) with named rows -> feature tables.

Each extractor is a scikit-learn transformer that finds the signals it needs by their
"channel/field" names (`channel_names`) and computes what the channels allow:

- `SherpaTTFeatures`: SherpaTT's proprioceptive signals (forces, torque, current, powers,
  friction coefficients, accelerations, speed deviation, longitudinal stiffness, sinkage),
  four moments each (seed 002);
- `HapticFeatures`: ALoF's six haptic features per channel (seed 003);
- `StepFeatures`: SAIL-R's per-step taxel and motor features of Table 1 (seed 001);

plus the validity indices `wb_index` and `pc_index` that rank features (seed 002).
"""

from terrainlog.features.channels import ChannelSet, MissingChannelsError, check_channel_names
from terrainlog.features.haptic import HAPTIC_FEATURES, HapticFeatures, haptic_features
from terrainlog.features.moments import MOMENTS, moments
from terrainlog.features.segments import as_segments
from terrainlog.features.sherpatt import SHERPATT_SOURCES, SherpaTTFeatures, sherpatt_signals
from terrainlog.features.steps import STEP_SOURCES, StepFeatures, step_features
from terrainlog.features.validity import pc_index, wb_index

__all__ = [
    "HAPTIC_FEATURES",
    "MOMENTS",
    "SHERPATT_SOURCES",
    "STEP_SOURCES",
    "ChannelSet",
    "HapticFeatures",
    "MissingChannelsError",
    "SherpaTTFeatures",
    "StepFeatures",
    "as_segments",
    "check_channel_names",
    "haptic_features",
    "moments",
    "pc_index",
    "sherpatt_signals",
    "step_features",
    "wb_index",
]
