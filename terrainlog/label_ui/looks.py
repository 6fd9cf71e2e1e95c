"""The labelling UI's colours: one per terrain, paled for a model's suggestion."""

from __future__ import annotations

import math

__all__ = [
    "PALETTE",
    "UNLABELLED",
    "hex_colour",
    "suggestion_colour",
    "terrain_colours",
]

UNLABELLED = (150, 150, 150)
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (90, 90, 200),
)


def terrain_colours(terrains: list[str]) -> dict[str, tuple[int, int, int]]:
    return {t: PALETTE[i % len(PALETTE)] for i, t in enumerate(terrains)}


def hex_colour(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def suggestion_colour(rgb: tuple[int, int, int], confidence: float) -> tuple[int, int, int]:
    """A terrain colour paled towards white the less confident the model is (an unknown
    confidence counts as 0.5): the look of a segment only a model labelled."""
    sure = 0.5 if not math.isfinite(confidence) else min(max(confidence, 0.0), 1.0)
    share = 0.25 + 0.6 * sure
    return tuple(round(255 * (1 - share) + c * share) for c in rgb)  # type: ignore[return-value]
