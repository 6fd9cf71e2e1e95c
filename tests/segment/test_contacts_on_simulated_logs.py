"""Contact detectors against the simulator's true stance phases (synthetic data)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import ingest_cli

from terrainlog.simulate import load_truth, simulate
from terrainlog.store import Store


def score(detected: pd.DataFrame, truth: pd.DataFrame) -> tuple[float, float]:
    """F1 (a detection matches a true phase when they overlap by half of the longer) and the
    median onset error in samples, over the true phases that lie wholly inside the log."""
    tp = fp = fn = 0
    onsets = []
    for leg, true_leg in truth.groupby("leg"):
        true = true_leg[["start_index", "end_index", "complete"]].to_numpy()
        det = detected[detected.member == leg][["start_index", "end_index"]].to_numpy()
        matched: set[int] = set()
        for a, b in det:
            overlap = np.minimum(b, true[:, 1]) - np.maximum(a, true[:, 0])
            j = int(np.argmax(overlap))
            longer = max(b - a, true[j, 1] - true[j, 0])
            if overlap[j] >= 0.5 * longer and j not in matched:
                matched.add(j)
                if true[j, 2]:
                    tp += 1
                    onsets.append(a - true[j, 0])
            elif true[j, 2] or overlap[j] <= 0:
                fp += 1
        fn += sum(1 for j, row in enumerate(true) if row[2] and j not in matched)
    return 2 * tp / (2 * tp + fp + fn), float(np.median(np.abs(onsets)))


@pytest.fixture(scope="module", params=["hexapod", "quadruped"])
def simulated(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Store, pd.DataFrame, pd.DataFrame]:
    out = tmp_path_factory.mktemp(f"sim-{request.param}")
    log = simulate(out, robot=request.param, duration_s=40.0, seed=7)
    store = out / "store"
    assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(store)) == 0
    s = Store.open(store)
    return s, s.segments_table().to_pandas(), load_truth(log).stances.to_pandas()


@pytest.mark.parametrize("rule", ["force_threshold", "accel_sign"])
def test_detectors_find_the_true_stance_phases(simulated, rule: str) -> None:  # type: ignore[no-untyped-def]
    _store, segments, truth = simulated
    contacts = segments[(segments.kind == "contact") & segments.params.str.contains(rule)]
    assert set(contacts.member) == set(truth.leg)
    f1, onset = score(contacts, truth)
    assert f1 >= 0.95, f"{rule}: F1 {f1:.3f}"
    assert onset <= 2, f"{rule}: median onset error {onset} samples"


def test_patches_follow_the_dgps_track(simulated) -> None:  # type: ignore[no-untyped-def]
    _store, segments, _truth = simulated
    patches = segments[segments.kind == "patch"].sort_values("start_index")
    lengths = (patches.end_m - patches.start_m).to_numpy()[:-1]
    assert len(patches) > 10
    assert np.median(lengths) == pytest.approx(0.3, abs=0.02)
