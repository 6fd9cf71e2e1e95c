"""SherpaTT's forward selection: ranking, the acceptance rule and the internal splits."""

from __future__ import annotations

import numpy as np
import pytest

from terrainlog.models.sherpatt import ForwardSelectionSVC, internal_splits


def _table(n: int = 150, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.repeat([0, 1, 2], n // 3)
    noise = rng.standard_normal((n, 4))
    informative = np.column_stack([y + 0.3 * rng.standard_normal(n), (y == 2) * 1.0])
    return np.column_stack([noise[:, :2], informative, noise[:, 2:]]), y


@pytest.mark.parametrize("validity", ["wb", "pc", "intersection", "union"])
def test_keeps_informative_features_and_drops_noise(validity: str) -> None:
    x, y = _table()
    names = tuple(f"f{i}" for i in range(x.shape[1]))
    model = ForwardSelectionSVC(validity=validity, feature_names=names).fit(x, y)
    assert "f2" in model.selected_features_
    assert not {"f0", "f1", "f4", "f5"} & set(model.selected_features_)
    assert model.score(*_table(seed=1)) > 0.9


def test_curve_follows_the_ranking_and_the_rule() -> None:
    x, y = _table()
    model = ForwardSelectionSVC(validity="wb", f1_gain=0.005).fit(x, y)
    ranked = np.argsort(model.validity_indices_["wb"], kind="stable")
    assert [name for name, _f1, _ok in model.selection_curve_] == [f"x{i}" for i in ranked]
    best = 0.0
    for _name, f1, accepted in model.selection_curve_:
        assert accepted == (f1 - best > 0.005)
        best = f1 if accepted else best


def test_a_start_above_reach_keeps_the_best_ranked_feature() -> None:
    x, y = _table()
    with pytest.warns(UserWarning, match="keeping the best-ranked"):
        model = ForwardSelectionSVC(start_f1=1.5).fit(x, y)
    assert model.selected_ == [int(np.argsort(model.validity_indices_["wb"])[0])]


def test_splits_with_groups_keep_runs_apart() -> None:
    y = np.repeat([0, 1], 60)
    groups = np.repeat(np.arange(12), 10)
    splits = internal_splits(y, groups, 3, 0.25, 0)
    assert len(splits) == 3
    for train, test in splits:
        assert not set(groups[train]) & set(groups[test])
        assert len(np.unique(y[train])) == 2


def test_splits_without_groups_are_stratified_shuffles() -> None:
    y = np.repeat([0, 1, 2], 20)
    splits = internal_splits(y, None, 3, 0.25, 0)
    assert len(splits) == 3
    for _train, test in splits:
        assert len(test) == 15 and set(np.bincount(y[test])) == {5}


def test_groups_reach_the_selection_through_fit() -> None:
    x, y = _table()
    runs = np.arange(len(y)) % 10
    a = ForwardSelectionSVC().fit(x, y, groups=runs).selection_curve_
    b = ForwardSelectionSVC().fit(x, y).selection_curve_
    assert [f for _n, f, _a in a] != [f for _n, f, _a in b]


def test_bad_parameters() -> None:
    x, y = _table()
    with pytest.raises(ValueError, match="validity must be one of"):
        ForwardSelectionSVC(validity="best").fit(x, y)
    with pytest.raises(ValueError, match="feature_names has 2 names for 6"):
        ForwardSelectionSVC(feature_names=("a", "b")).fit(x, y)
