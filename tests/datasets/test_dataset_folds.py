"""Group k-fold assignment: whole groups, every fold filled, stratified, seeded."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from terrainlog.datasets.folds import assign_folds
from terrainlog.datasets.model import DatasetError


def groups_and_labels() -> tuple[list[str], list[str]]:
    """20 runs of one terrain each (10 snow, 10 ice), 3 to 22 segments per run."""
    groups, labels = [], []
    for run in range(20):
        size = 3 + run
        groups += [f"run{run:02d}"] * size
        labels += ["snow" if run % 2 else "ice"] * size
    return groups, labels


def test_no_group_is_in_two_folds_and_every_fold_is_used() -> None:
    groups, labels = groups_and_labels()
    folds = assign_folds(groups, labels, 5, seed=0)
    fold_of: dict[str, set[int]] = {}
    for g, f in zip(groups, folds, strict=True):
        fold_of.setdefault(g, set()).add(int(f))
    assert all(len(f) == 1 for f in fold_of.values())
    assert set(folds.tolist()) == {0, 1, 2, 3, 4}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_folds_are_stratified_by_label(seed: int) -> None:
    groups, labels = groups_and_labels()
    folds = assign_folds(groups, labels, 5, seed=seed)
    per_fold = Counter(zip(folds.tolist(), labels, strict=True))
    totals = Counter(labels)
    for fold in range(5):
        for label in ("ice", "snow"):
            share = per_fold[fold, label] / totals[label]
            assert 0.12 <= share <= 0.3, (fold, label, share)  # 0.2 would be perfect


def test_the_seed_decides_and_the_same_seed_repeats() -> None:
    groups, labels = groups_and_labels()
    first = assign_folds(groups, labels, 5, seed=1)
    assert np.array_equal(first, assign_folds(groups, labels, 5, seed=1))
    assert not np.array_equal(first, assign_folds(groups, labels, 5, seed=2))


def test_fewer_groups_than_folds_is_an_error_and_one_fold_is_no_split() -> None:
    with pytest.raises(DatasetError, match="3 groups cannot fill 5 folds"):
        assign_folds(["a", "b", "c"], ["x", "x", "y"], 5, seed=0)
    assert assign_folds(["a", "b"], ["x", "y"], 1, seed=0).tolist() == [0, 0]


def test_a_fold_is_never_left_empty() -> None:
    # one huge group and four tiny ones: the greedy rule alone would pile the tiny ones together
    groups = ["big"] * 100 + ["a", "b", "c", "d"]
    labels = ["x"] * 104
    folds = assign_folds(groups, labels, 5, seed=3)
    assert set(folds.tolist()) == {0, 1, 2, 3, 4}
