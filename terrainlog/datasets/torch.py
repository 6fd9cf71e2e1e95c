"""A PyTorch view of a loaded dataset: `TorchSegments(dataset)[i] -> (tensor, label index)`.

PyTorch is a dependency of terrainlog; in an environment where it was removed, importing this
module raises an ImportError that says which release to install.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from typing import Any

import numpy as np

from terrainlog.datasets.load import Dataset

__all__ = ["TorchSegments"]

INSTALL_HINT = "pip install torch==2.13.0 (terrainlog's pin)"


def _import_torch() -> Any:
    try:
        return importlib.import_module("torch")
    except ImportError as exc:
        raise ImportError(
            f"terrainlog.datasets.torch needs PyTorch, which is not installed: {INSTALL_HINT}"
        ) from exc


torch = _import_torch()
_TorchDataset: Any = torch.utils.data.Dataset


class TorchSegments(_TorchDataset):  # type: ignore[misc]
    """Segments of `dataset` as (float tensor (rows, samples), label index) pairs.

    `folds` keeps only the segments of those folds (e.g. every fold but the held-out one);
    `fill_invalid` replaces the NaN of invalid samples with a number. Tensors share memory
    with `dataset.X` unless `fill_invalid` is given.
    """

    def __init__(
        self,
        dataset: Dataset,
        folds: Iterable[int] | None = None,
        fill_invalid: float | None = None,
    ) -> None:
        super().__init__()
        self.dataset = dataset
        if folds is None:
            self.positions = np.arange(len(dataset))
        else:
            wanted = np.array(sorted(set(folds)), dtype=np.int64)
            self.positions = np.flatnonzero(np.isin(dataset.folds, wanted))
        values = dataset.X
        if fill_invalid is not None:
            values = np.nan_to_num(values, nan=fill_invalid)
        self._values = torch.from_numpy(values)
        self.classes = dataset.classes

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def __getitem__(self, item: int) -> tuple[Any, int]:
        position = int(self.positions[item])
        return self._values[position], int(self.dataset.y[position])
