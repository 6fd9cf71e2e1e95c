"""The pipelines on stances of a simulated hexapod (simulate, ingest, contact segments).

Slow (about 25 s): simulating and ingesting a minute of log takes 10 s, then every pipeline
is fitted. The stances of one log are split at random (stratified), which overstates what a
split by run would give: this shows that the pipelines learn the simulator's terrains, not
how well they generalise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from segment_data import build
from simulated_steps import JOINT, channel_names, simulated_steps
from sklearn.model_selection import train_test_split

from terrainlog.models.registry import pipeline_names

pytestmark = pytest.mark.slow

PARAMS: dict[str, dict[str, Any]] = {
    "sherpatt-svm": {"drive_joint": f"_{JOINT}"},
    "sailr-svm-puk": {"drive_joint": f"_{JOINT}", "rate_hz": 200.0},
    "alof-adaboost": {"rate_hz": 200.0},
    "rocket-fusion": {"rate_hz": 200.0},
}


@pytest.fixture(scope="module")
def stances(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, ...]:
    x, y = simulated_steps(Path(tmp_path_factory.mktemp("hexapod")))
    common = [t for t, n in zip(*np.unique(y, return_counts=True), strict=True) if n >= 20]
    keep = np.isin(y, common)
    assert len(common) >= 4
    return tuple(
        train_test_split(x[keep], y[keep], test_size=0.3, stratify=y[keep], random_state=0)
    )


@pytest.mark.parametrize("name", pipeline_names())
def test_learns_the_simulated_terrains(name: str, stances: tuple[np.ndarray, ...]) -> None:
    x_train, x_test, y_train, y_test = stances
    model = build(name, channel_names(), **PARAMS.get(name, {})).fit(x_train, y_train)
    chance = 1.0 / len(np.unique(y_train))
    assert model.score(x_test, y_test) > max(0.8, 3 * chance)
