"""Model files saved before pipelines were declared on their estimators (commit d3e8f56:
registry config dataclasses, `LEARNED_ESTIMATORS`, a fixed `TRUSTED_TYPES`) still load and
give the confidences they gave when saved: skops files of a rocket and a per-step pipeline,
network files of a supervised and a contrastive one.

The files were fitted on 40 SYNTHETIC segments (2 rows x 64 samples, standard normal, class
b's first row raised by 1), which `_segments` makes again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terrainlog.models.persist import load_model

HERE = Path(__file__).parent / "old_models"
EXPECTED = json.loads((HERE / "expected.json").read_text())


def _segments() -> np.ndarray:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 2, 64))
    y = np.array(["a", "b"] * 20)
    X[y == "b", 0] += 1.0
    return X


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_model_file_of_an_older_run_loads_and_predicts_as_saved(name: str) -> None:
    model = load_model(HERE / f"{name}.model", EXPECTED[name]["sha256"])
    _labels, confidence = model.predict_confidence(_segments())
    np.testing.assert_allclose(confidence, EXPECTED[name]["confidence"], rtol=1e-9, atol=1e-9)
