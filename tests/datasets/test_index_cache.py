"""The dataset index cache (datasets/index_cache.py): a load served from it gives what a load
that rebuilds the index gives; a damaged cache, or one holding another version's index, is
detected, reported and rebuilt; label events appended later do not reach a cached version."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dataset_helpers import append_labels, label_event, sample_store

from terrainlog.datasets import Dataset, DatasetSpec, create_dataset, load_dataset
from terrainlog.datasets.catalog import Catalog
from terrainlog.datasets.index_cache import (
    cache_path,
    cache_problems,
    datasets_cache_root,
    store_cache_problems,
)
from terrainlog.store import Store
from terrainlog.store.verify import verify


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return sample_store(tmp_path)


def _same(a: Dataset, b: Dataset) -> None:
    assert np.array_equal(a.X, b.X, equal_nan=True)
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.groups, b.groups)
    np.testing.assert_array_equal(a.folds, b.folds)
    assert a.classes == b.classes
    assert a.segments.equals(b.segments)
    assert a.segments.column_names == b.segments.column_names


def _windows(store: Store, name: str = "w", folds: int = 5, seed: int = 0) -> str:
    spec = DatasetSpec(kind="window", channels=("wheels",), folds=folds, seed=seed)
    return create_dataset(store, name, spec).version.ref


def test_a_cached_load_equals_a_rebuilt_one_and_later_labels_do_not_reach_it(root: Path) -> None:
    store = Store.open(root)
    ref = _windows(store)
    info = Catalog(store).resolve(ref)
    path = cache_path(store, info)
    path.unlink(missing_ok=True)
    rebuilt = load_dataset(store, ref)  # rebuilds the index and writes the cache
    assert path.is_file()
    cached = load_dataset(store, ref)
    _same(rebuilt, cached)
    assert len(cached) > 100 and len(cached.classes) >= 2
    # a relabelled segment: the version (pinned tables) and its cached load stay as they were
    first = cached.segments.column("segment_id")[0].as_py()
    other = next(c for c in cached.classes if c != cached.labels[0])
    append_labels(root, [label_event(first, other, n=1)])
    _same(cached, load_dataset(store, ref))
    assert cache_problems(store, Catalog(store).all_versions()) == []


def test_a_damaged_cache_is_reported_and_rebuilt(root: Path) -> None:
    store = Store.open(root)
    ref = _windows(store)
    expected = load_dataset(store, ref)
    path = cache_path(store, Catalog(store).resolve(ref))
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    [(where, problem)] = cache_problems(store, Catalog(store).all_versions())
    assert where == path and "sha256" in problem
    [fault] = verify(Store.open(root), deep=False)  # `store verify` names it too
    assert fault.code == "cache-corrupt" and fault.path == str(path)
    _same(expected, load_dataset(store, ref))
    assert path.read_bytes() != bytes(raw)  # written again, whole
    assert cache_problems(store, Catalog(store).all_versions()) == []
    assert verify(Store.open(root), deep=False) == []


def test_a_cache_of_another_selection_is_not_served(root: Path) -> None:
    store = Store.open(root)
    ref_a = _windows(store, "a", folds=3, seed=1)
    ref_b = _windows(store, "b", folds=5, seed=2)
    a, b = load_dataset(store, ref_a), load_dataset(store, ref_b)
    assert not np.array_equal(a.folds, b.folds)
    catalog = Catalog(store)
    path_a = cache_path(store, catalog.resolve(ref_a))
    path_a.write_bytes(cache_path(store, catalog.resolve(ref_b)).read_bytes())  # whole, but b's
    [(where, problem)] = cache_problems(store, catalog.all_versions())
    assert where == path_a and "another index" in problem
    _same(a, load_dataset(store, ref_a))
    stray = datasets_cache_root(store) / ("0" * 64 + ".arrow")
    stray.write_bytes(path_a.read_bytes())
    [(where, problem)] = cache_problems(store, catalog.all_versions())
    assert where == stray and "no dataset version" in problem
    assert store_cache_problems(store) == [(where, problem)]
    assert store_cache_problems(store, orphans=False) == []
