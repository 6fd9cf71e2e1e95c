"""Versioned datasets of labelled segments: create, load, compare and tag them.

    from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
    create_dataset(store, "windows", DatasetSpec(kind="window", filters=("channels has imu",)))
    ds = load_dataset(store, "windows@1")     # ds.X, ds.y, ds.classes, ds.groups, ds.folds
    train, test = ds.fold_split(0)

The names below are imported when first used, so importing this package (as
`terrainlog.cli.dataset`, the `dataset` commands, does) stays light.
`terrainlog.datasets.torch.TorchSegments` is the PyTorch view (torch is a dependency of
terrainlog; README's "Labels and dataset versions" shows it in use).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.datasets.create import Created, create_dataset
    from terrainlog.datasets.diff import DatasetDiff, diff_datasets
    from terrainlog.datasets.load import Dataset, load_dataset, load_index
    from terrainlog.datasets.model import DatasetError, DatasetRef, DatasetSpec, DatasetVersion

__all__ = [
    "Catalog",
    "Created",
    "Dataset",
    "DatasetDiff",
    "DatasetError",
    "DatasetRef",
    "DatasetSpec",
    "DatasetVersion",
    "create_dataset",
    "diff_datasets",
    "load_dataset",
    "load_index",
]

_HOME = {
    "Catalog": "catalog",
    "Created": "create",
    "create_dataset": "create",
    "DatasetDiff": "diff",
    "diff_datasets": "diff",
    "Dataset": "load",
    "load_dataset": "load",
    "load_index": "load",
    "DatasetError": "model",
    "DatasetRef": "model",
    "DatasetSpec": "model",
    "DatasetVersion": "model",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
