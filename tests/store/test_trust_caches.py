"""Caches are derived data, never believed unchecked: values overwritten in a columnar cache
(same size), two logs' caches swapped, bytes flipped in a dataset's arrays cache: every load
still gives the arrays of the logs themselves (the cache is rebuilt), and `store verify`
names each damage as `cache-corrupt` until then."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from store_helpers import ingest_into

from terrainlog.datasets import Dataset, DatasetSpec, create_dataset, load_dataset
from terrainlog.datasets.arrays_cache import arrays_path
from terrainlog.datasets.catalog import Catalog
from terrainlog.store import Store
from terrainlog.store.verify import verify_root


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("trust-caches") / "store"
    for run in ("ICE", "SNOW", "MIXED"):
        ingest_into(root, SAMPLE / run)
    store = Store.open(root)
    create_dataset(store, "w", DatasetSpec(kind="window", channels=("wheels",), folds=3))
    load_dataset(root, "w")  # the columnar caches, the index and arrays caches
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    shutil.copytree(template, tmp_path / "store")
    return tmp_path / "store"


def columns(root: Path) -> list[Path]:
    found = sorted((root / "cache" / "columnar").glob("*/columns.bin"))
    assert len(found) == 3
    return found


def same(a: Dataset, b: Dataset) -> None:
    assert a.X.shape == b.X.shape and len(a) > 20
    assert np.array_equal(a.X, b.X, equal_nan=True)
    np.testing.assert_array_equal(a.valid, b.valid)


def truth(root: Path) -> Dataset:
    """The arrays read from the logs themselves, no cache involved."""
    fresh = root.parent / "fresh"
    shutil.copytree(root, fresh, ignore=shutil.ignore_patterns("cache"))
    return load_dataset(fresh, "w", arrays_cache=False)


def cache_faults(root: Path) -> list[str]:
    return [f.code for f in verify_root(root)[1]]


def test_values_overwritten_in_a_columnar_cache_are_not_served(root: Path) -> None:
    expected = truth(root)
    data = columns(root)[0]
    raw = bytearray(data.read_bytes())
    raw[64:4096] = bytes(len(raw[64:4096]))  # zeros over values: the same size
    data.write_bytes(bytes(raw))
    assert cache_faults(root) == ["cache-corrupt"]
    same(load_dataset(root, "w", arrays_cache=False), expected)
    assert cache_faults(root) == []  # rebuilt by that load


def test_two_logs_columnar_caches_swapped_are_not_served(tmp_path: Path) -> None:
    """Two simulated logs of one length: their columns.bin have the same size, so only the
    digest (bound to each log's object) tells one from the other."""
    from conftest import ingest_cli

    from terrainlog.simulate import simulate

    root = tmp_path / "sim"
    for seed in (1, 2):
        log = simulate(tmp_path, duration_s=8.0, seed=seed, terrains=["asphalt", "sand"])
        assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(root)) == 0
    store = Store.open(root)
    rows = store.logs_table().to_pylist()
    for row in rows:  # build each log's columnar cache
        with store.open_log(row, columnar=True) as log:
            log.read_many(dict.fromkeys(log.channels))
    a, b = sorted((root / "cache" / "columnar").glob("*/columns.bin"))
    assert a.stat().st_size == b.stat().st_size
    data_a, data_b = a.read_bytes(), b.read_bytes()
    assert data_a != data_b
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    assert [f.code for f in verify_root(root)[1]] == ["cache-corrupt", "cache-corrupt"]
    for row in rows:  # a log read through its cache gives its own samples
        with store.open_log(row, columnar=True) as log, store.open_log(row) as plain:
            names = dict.fromkeys(plain.channels)
            cached, direct = log.read_many(names), plain.read_many(names)
            for name in names:
                assert np.array_equal(cached[name].values, direct[name].values, equal_nan=True)
    assert verify_root(root)[1] == []


def test_one_value_changed_in_a_columnar_cache_is_not_served(root: Path) -> None:
    """One float of each log's wheels channel made another: sizes and manifests unchanged."""
    import json

    expected = truth(root)
    for data in columns(root):
        entry = json.loads((data.parent / "manifest.json").read_text())["channels"]["wheels"]
        at = int(entry["values_at"]) + 8 * (int(entry["samples"]) // 2)  # a value mid-log
        raw = bytearray(data.read_bytes())
        raw[at : at + 8] = np.float64(123.456).tobytes()
        data.write_bytes(bytes(raw))
    same(load_dataset(root, "w", arrays_cache=False), expected)


def test_flipped_bytes_in_the_arrays_cache_are_not_served(root: Path) -> None:
    expected = truth(root)
    store = Store.open(root)
    path = arrays_path(store, Catalog(store).resolve("w"))
    raw = bytearray(path.read_bytes())
    for at in range(len(raw) - 4000, len(raw) - 3000, 97):  # inside X's bytes
        raw[at] ^= 0x5A
    path.write_bytes(bytes(raw))
    assert cache_faults(root) == ["cache-corrupt"]
    same(load_dataset(root, "w"), expected)
    assert cache_faults(root) == []  # written again by that load
    same(load_dataset(root, "w"), expected)  # and served


def test_fifos_and_links_in_place_of_caches_are_not_read(root: Path) -> None:
    """A FIFO would block a reader forever, a link to /proc would be read as a cache."""
    import os

    expected = truth(root)
    store = Store.open(root)
    arrays = arrays_path(store, Catalog(store).resolve("w"))
    arrays.unlink()
    os.mkfifo(arrays)
    index = arrays.with_suffix(".arrow")
    index.unlink()
    index.symlink_to("/proc/self/status")
    first, second = columns(root)[:2]
    first.unlink()
    os.mkfifo(first)
    second.unlink()
    second.symlink_to("/proc/self/status")
    assert "cache-corrupt" in cache_faults(root)
    same(load_dataset(root, "w"), expected)
    same(load_dataset(root, "w", arrays_cache=False), expected)
