"""The bundled BorealTC sample as a store with 5 s wheel windows and the dataset version
`steps@1` of step targets (MIXED/00 labels each wheel row), for the job tests that train
on time steps."""

from __future__ import annotations

from pathlib import Path

from conftest import SAMPLE, ingest_cli

from terrainlog.datasets import DatasetSpec, create_dataset
from terrainlog.segment.spec import WindowSpec
from terrainlog.segment.stored import segment_stored
from terrainlog.store import Store

__all__ = ["STEPS", "step_store"]

STEPS = DatasetSpec(
    kind="window", filters=("param.length_s == 5",), channels=("wheels",), folds=2, targets="step"
)


def step_store(root: Path) -> Path:
    """Ingest the sample into a new store at `root`, add 5 s windows and create `steps@1`."""
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    store = Store.open(root)
    segment_stored(store, WindowSpec(length_s=5.0, stride_s=5.0))
    create_dataset(store, "steps", STEPS)
    return root
