"""The panels of a labelling page, one module each: `queue` (order, filters, search,
progress), `segment` (the segment's text, next and previous, its claim), `signals` (the
whole-log strip and the plots), `path` (the 3D path and its markers), `labelling`
(terrain keys, undo, label options, contact review and boundaries), `spans` (a time span
selected by a drag, labelled with one key) and `review` (reviewer mode: disagreements,
settling, agreement per pair of authors). The view (`label_ui/view.py`) builds them and
decides what a change redraws."""

from terrainlog.label_ui.panels.labelling import LabellingPanel
from terrainlog.label_ui.panels.path import PathPanel
from terrainlog.label_ui.panels.queue import QueuePanel
from terrainlog.label_ui.panels.review import ReviewPanel
from terrainlog.label_ui.panels.segment import SegmentPanel
from terrainlog.label_ui.panels.signals import SignalsPanel
from terrainlog.label_ui.panels.spans import SpansPanel

__all__ = [
    "LabellingPanel",
    "PathPanel",
    "QueuePanel",
    "ReviewPanel",
    "SegmentPanel",
    "SignalsPanel",
    "SpansPanel",
]
