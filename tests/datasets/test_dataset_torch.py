"""The PyTorch view: (tensor, label index) pairs, fold selection, and the hint without torch."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dataset_helpers import sample_store

from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.store import Store


def test_torch_segments_feed_a_data_loader(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from terrainlog.datasets.torch import TorchSegments

    root = sample_store(tmp_path)
    store = Store.open(root)
    spec = DatasetSpec(kind="patch", length=32, channels=("wheels",), folds=3)
    data = load_dataset(store, create_dataset(store, "patches", spec).version.ref)
    view = TorchSegments(data)
    assert isinstance(view, torch.utils.data.Dataset) and len(view) == len(data)
    tensor, label = view[5]
    assert tensor.shape == (4, 32) and tensor.dtype == torch.float32
    assert np.array_equal(tensor.numpy(), data.X[5], equal_nan=True) and label == data.y[5]
    loader = torch.utils.data.DataLoader(view, batch_size=64, shuffle=False)
    batch, labels = next(iter(loader))
    assert batch.shape == (64, 4, 32) and labels.dtype == torch.int64
    train = TorchSegments(data, folds=[0, 1], fill_invalid=0.0)
    assert len(train) == int(np.isin(data.folds, [0, 1]).sum())
    assert not any(torch.isnan(train[i][0]).any() for i in range(len(train)))


def test_without_torch_the_error_names_the_release() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "try:\n"
        "    import terrainlog.datasets.torch\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert "needs PyTorch" in out and "pip install torch==2.13.0" in out
