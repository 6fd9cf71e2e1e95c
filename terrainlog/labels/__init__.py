"""Labels: append-only label events per segment, the store's terrain taxonomy, label files
exchanged with other tools, agreement between labellers (`agreement`), and spans (`spans`).

The names below load their module on first use, so `terrainlog --help` does not pay for
pyarrow and deltalake.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from terrainlog.labels.agreement import (
        AgreementReport,
        Disagreement,
        PairAgreement,
        agreement,
        agreement_report,
        disagreements,
    )
    from terrainlog.labels.current import RULES, resolve
    from terrainlog.labels.events import (
        Appended,
        LabelError,
        LabelEvent,
        append_events,
        check_events,
        commit_events,
        current_labels,
        label_counts,
        label_history,
        labels_outside,
        read_events,
    )
    from terrainlog.labels.io import Imported, export_labels, import_labels
    from terrainlog.labels.spans import Span, SpanAction, active_spans, label_span, undo_span
    from terrainlog.labels.taxonomy import (
        Attribute,
        Taxonomy,
        TaxonomyError,
        Terrain,
        add_terrains,
        admit_labels,
        builtin_taxonomy,
        ensure_taxonomy,
        install_taxonomy,
        load_taxonomy,
        store_taxonomy,
    )

__all__ = [
    "RULES",
    "AgreementReport",
    "Appended",
    "Attribute",
    "Disagreement",
    "Imported",
    "LabelError",
    "LabelEvent",
    "PairAgreement",
    "Span",
    "SpanAction",
    "Taxonomy",
    "TaxonomyError",
    "Terrain",
    "active_spans",
    "add_terrains",
    "admit_labels",
    "agreement",
    "agreement_report",
    "append_events",
    "builtin_taxonomy",
    "check_events",
    "commit_events",
    "current_labels",
    "disagreements",
    "ensure_taxonomy",
    "export_labels",
    "import_labels",
    "install_taxonomy",
    "label_counts",
    "label_history",
    "label_span",
    "labels_outside",
    "load_taxonomy",
    "read_events",
    "resolve",
    "store_taxonomy",
    "undo_span",
]

_MODULES = {
    "agreement": (
        "AgreementReport",
        "Disagreement",
        "PairAgreement",
        "agreement",
        "agreement_report",
        "disagreements",
    ),
    "current": ("RULES", "resolve"),
    "events": (
        "Appended",
        "LabelError",
        "LabelEvent",
        "append_events",
        "check_events",
        "commit_events",
        "current_labels",
        "label_counts",
        "label_history",
        "labels_outside",
        "read_events",
    ),
    "io": ("Imported", "export_labels", "import_labels"),
    "spans": ("Span", "SpanAction", "active_spans", "label_span", "undo_span"),
    "taxonomy": (
        "Attribute",
        "Taxonomy",
        "TaxonomyError",
        "Terrain",
        "add_terrains",
        "admit_labels",
        "builtin_taxonomy",
        "ensure_taxonomy",
        "install_taxonomy",
        "load_taxonomy",
        "store_taxonomy",
    ),
}
_HOME = {name: module for module, names in _MODULES.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"terrainlog.labels.{module}"), name)
