"""Group k-fold assignment, stratified by label as far as the groups allow.

Every group (a run, or any other column's value) goes whole into one fold, so no group is on
both sides of a split. The aim is that each fold holds 1/k of every label's segments and 1/k
of all segments. The cost of an assignment is

    sum over labels c of  sum over folds f of (k * n[f, c] - N[c])^2 / N[c]^2
    + sum over folds f of (k * n[f] - N)^2 / N^2

(n: segments in the fold, N: segments in all). Groups are taken in an order fixed by the seed
(sha256 of seed and group name, so no random generator's version matters) and each goes to
the fold where the cost grows least; ties go to the fold with fewer segments, then the lower
number. A fold is never left empty while groups remain for it. Then single groups move to
another fold while that lowers the cost (never emptying a fold). Costs are exact integers
(scaled by the product of the squared totals), so the same input gives the same folds on
every machine, which the dataset's index hash relies on.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from terrainlog.datasets.model import DatasetError

__all__ = ["DEFAULT_FOLDS", "assign_folds", "fitted_folds"]

I64 = npt.NDArray[np.int64]
MAX_PASSES = 10
DEFAULT_FOLDS = 5  # `dataset create` without --folds (fewer when there are fewer groups)


def fitted_folds(groups: int, folds: int = DEFAULT_FOLDS) -> int:
    """The folds of a split that asked for none: `folds`, or one per group when there are
    fewer groups (one group gives one fold: a version to look at or to train on, which
    `train` cannot score run-wise until a second group comes)."""
    return groups if 1 <= groups < folds else folds


def assign_folds(groups: Sequence[str], labels: Sequence[str], folds: int, seed: int) -> I64:
    """The fold (0..folds-1) of every segment, given its group and its label."""
    if folds < 1:
        raise DatasetError(f"--folds {folds}: need at least 1")
    names = sorted(set(groups))
    if folds == 1 or not names:
        return np.zeros(len(groups), dtype=np.int64)
    if len(names) < folds:
        raise DatasetError(
            f"{len(names)} groups cannot fill {folds} folds without splitting a group; "
            f"use --folds {len(names)} or fewer"
        )
    state = _State.start(_label_counts(names, groups, labels), folds)
    order = sorted(range(len(names)), key=lambda g: _seeded_key(seed, names[g]))
    state.place_greedily(order)
    state.improve()
    position = {name: i for i, name in enumerate(names)}
    return np.array([state.fold_of[position[g]] for g in groups], dtype=np.int64)


def _label_counts(
    names: list[str], groups: Sequence[str], labels: Sequence[str]
) -> list[list[int]]:
    classes = {label: i for i, label in enumerate(sorted(set(labels)))}
    position = {name: i for i, name in enumerate(names)}
    counts = [[0] * len(classes) for _ in names]
    for group, label in zip(groups, labels, strict=True):
        counts[position[group]][classes[label]] += 1
    return counts


def _seeded_key(seed: int, group: str) -> str:
    return hashlib.sha256(f"{seed}|{group}".encode()).hexdigest()


@dataclass
class _State:
    counts: list[list[int]]  # per group, per label (the last column: all segments)
    targets: list[int]  # per label, then all: the totals N
    weights: list[int]  # integer 1 / N^2, scaled by the product of all N^2
    folds: int
    in_fold: list[list[int]]
    groups_in: list[int]
    fold_of: list[int]

    @classmethod
    def start(cls, label_counts: list[list[int]], folds: int) -> _State:
        counts = [[*row, sum(row)] for row in label_counts]
        targets = [sum(column) for column in zip(*counts, strict=True)]
        scale = math.prod(t * t for t in targets)
        return cls(
            counts=counts,
            targets=targets,
            weights=[scale // (t * t) for t in targets],
            folds=folds,
            in_fold=[[0] * len(targets) for _ in range(folds)],
            groups_in=[0] * folds,
            fold_of=[-1] * len(counts),
        )

    def _growth(self, group: int, fold: int, sign: int = 1) -> int:
        """How much the cost changes if `group` joins (sign 1) or leaves (-1) `fold`."""
        k, row, add = self.folds, self.in_fold[fold], self.counts[group]
        change = 0
        for n, a, target, weight in zip(row, add, self.targets, self.weights, strict=True):
            before, after = k * n - target, k * (n + sign * a) - target
            change += weight * (after * after - before * before)
        return change

    def _move(self, group: int, fold: int, sign: int) -> None:
        row = self.in_fold[fold]
        for i, a in enumerate(self.counts[group]):
            row[i] += sign * a
        self.groups_in[fold] += sign
        if sign > 0:
            self.fold_of[group] = fold

    def place_greedily(self, order: list[int]) -> None:
        for placed, group in enumerate(order):
            empty = [f for f in range(self.folds) if self.groups_in[f] == 0]
            must_fill = len(empty) >= len(order) - placed
            candidates = empty if must_fill else list(range(self.folds))
            best = min(candidates, key=lambda f: (self._growth(group, f), self.in_fold[f][-1], f))
            self._move(group, best, 1)

    def improve(self) -> None:
        for _ in range(MAX_PASSES):
            moved = False
            for group, source in enumerate(self.fold_of):
                if self.groups_in[source] == 1:
                    continue
                leaving = self._growth(group, source, -1)
                gains = [
                    (leaving + self._growth(group, f), f) for f in range(self.folds) if f != source
                ]
                change, target = min(gains)
                if change < 0:
                    self._move(group, source, -1)
                    self._move(group, target, 1)
                    moved = True
            if not moved:
                return
