"""The dataset arrays cache (datasets/arrays_cache.py): a load served from it gives exactly the
arrays a load that cuts and resamples the logs gives; a damaged, stale or misplaced file is
not served, is named by `store verify`, and is written again by the next load."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from dataset_helpers import sample_store

from terrainlog.datasets import Dataset, DatasetSpec, create_dataset, load_dataset
from terrainlog.datasets.arrays_cache import arrays_path
from terrainlog.datasets.catalog import Catalog
from terrainlog.datasets.index_cache import cache_problems, datasets_cache_root
from terrainlog.store import Store
from terrainlog.store.verify import verify


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sample_store(tmp_path_factory.mktemp("arrays-cache"))


@pytest.fixture(scope="module")
def refs(root: Path) -> dict[str, str]:
    store = Store.open(root)
    specs = {
        "windows": DatasetSpec(
            kind="window", filters=("channels has imu",), channels=("imu", "wheels")
        ),
        "patches": DatasetSpec(kind="patch", channels=("wheels",), length=64),
        "patches32": DatasetSpec(kind="patch", channels=("wheels",), length=32, dtype="float64"),
    }
    return {name: create_dataset(store, name, spec).version.ref for name, spec in specs.items()}


def _same_arrays(a: Dataset, b: Dataset) -> None:
    assert a.X.dtype == b.X.dtype and a.X.shape == b.X.shape
    assert np.array_equal(a.X, b.X, equal_nan=True)
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.segments.equals(b.segments)


def _path(root: Path, ref: str) -> Path:
    store = Store.open(root)
    return arrays_path(store, Catalog(store).resolve(ref))


def _problems(root: Path) -> list[tuple[Path, str]]:
    store = Store.open(root)
    return cache_problems(store, Catalog(store).all_versions())


@pytest.mark.parametrize("name", ["windows", "patches", "patches32"])
def test_a_cached_load_equals_the_uncached_one(root: Path, refs: dict[str, str], name: str) -> None:
    ref = refs[name]
    path = _path(root, ref)
    path.unlink(missing_ok=True)
    uncached = load_dataset(root, ref, arrays_cache=False)
    assert not path.exists()  # arrays_cache=False neither reads nor writes it
    built = load_dataset(root, ref)  # cuts the logs and writes the cache
    assert path.is_file()
    served = load_dataset(root, ref)
    _same_arrays(uncached, built)
    _same_arrays(uncached, served)
    small = load_dataset(root, ref, cache_bytes=1 << 16, arrays_cache=False)  # spans of logs
    _same_arrays(uncached, small)
    assert len(served) > 40
    served.X[0] += 1  # X is the load's own array, not a view of the file
    _same_arrays(uncached, load_dataset(root, ref))
    assert _problems(root) == []


def test_patches_are_resampled_linearly(root: Path, refs: dict[str, str]) -> None:
    """The float64 patches against np.interp of the log's own samples, patch by patch."""
    data = load_dataset(root, refs["patches32"])
    samples = data.segments.column("samples").to_numpy()
    assert data.X.shape[2] == 32 and np.any(samples != 32)
    store = Store.open(root)
    log_id = data.segments.column("log_id")[0].as_py()
    row = next(r for r in store.logs.read().to_pylist() if r["log_id"] == log_id)
    with store.open_log(row) as log:
        wheels = log.read("wheels").values
    starts = data.segments.column("start_index").to_numpy()
    ends = data.segments.column("end_index").to_numpy()
    mine = np.flatnonzero(data.segments.column("log_id").to_numpy(zero_copy_only=False) == log_id)
    assert len(mine) > 10
    for i in mine:
        part = wheels[:, starts[i] : ends[i]]
        at = np.linspace(0, part.shape[1] - 1, 32)
        expected = [np.interp(at, np.arange(part.shape[1]), r) for r in part]
        np.testing.assert_allclose(data.X[i], expected, rtol=1e-12, atol=1e-12)


def test_a_damaged_file_is_named_by_verify_and_written_again(
    root: Path, refs: dict[str, str]
) -> None:
    ref = refs["patches"]
    expected = load_dataset(root, ref, arrays_cache=False)
    load_dataset(root, ref)
    path = _path(root, ref)
    raw = bytearray(path.read_bytes())
    raw[-10] ^= 0xFF  # in valid's bytes: same size, so only the hash can tell
    path.write_bytes(bytes(raw))
    [(where, problem)] = _problems(root)
    assert where == path and "sha256" in problem
    [fault] = verify(Store.open(root), deep=False)
    assert fault.code == "cache-corrupt" and fault.path == str(path)
    path.write_bytes(bytes(raw[:-100]))  # torn: the size check refuses it
    _same_arrays(expected, load_dataset(root, ref))
    assert path.read_bytes() != bytes(raw[:-100])  # written again, whole
    assert _problems(root) == []
    assert verify(Store.open(root), deep=False) == []


def test_an_object_changed_since_is_not_served(root: Path, refs: dict[str, str]) -> None:
    ref = refs["windows"]
    expected = load_dataset(root, ref, arrays_cache=False)
    load_dataset(root, ref)
    path = _path(root, ref)
    before = path.read_bytes()
    store = Store.open(root)
    log_id = expected.segments.column("log_id")[0].as_py()
    logs = store.logs.read().to_pylist()
    sha = next(row["object_sha256"] for row in logs if row["log_id"] == log_id)
    obj = store.objects.path_of(sha)
    assert isinstance(obj, Path)
    stat = obj.stat()
    os.utime(obj, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    found = dict(_problems(root))  # every version cut from that object
    assert "another state" in found[path]
    assert all("another state" in problem for problem in found.values())
    _same_arrays(expected, load_dataset(root, ref))
    assert path.read_bytes() != before  # rebuilt from the object as it is now
    assert path not in dict(_problems(root))
    for other in refs.values():
        load_dataset(root, other)
    assert _problems(root) == []


def test_a_file_of_other_segments_or_of_no_version_is_not_served(
    root: Path, refs: dict[str, str]
) -> None:
    ref_a, ref_b = refs["patches"], refs["windows"]
    a = load_dataset(root, ref_a, arrays_cache=False)
    load_dataset(root, ref_a)
    load_dataset(root, ref_b)
    path_a, path_b = _path(root, ref_a), _path(root, ref_b)
    path_a.write_bytes(path_b.read_bytes())  # whole, but the windows' arrays
    [(where, problem)] = _problems(root)
    assert where == path_a and "other segments" in problem
    _same_arrays(a, load_dataset(root, ref_a))
    stray = datasets_cache_root(Store.open(root)) / ("0" * 64 + ".x")
    stray.write_bytes(path_a.read_bytes())
    [(where, problem)] = _problems(root)
    assert where == stray and "no dataset version" in problem
    stray.unlink()


def test_a_writer_that_died_leaves_nothing_for_long(root: Path, refs: dict[str, str]) -> None:
    ref = refs["patches32"]
    path = _path(root, ref)
    abandoned = path.with_name(f".{path.name}.dead0001.tmp")
    running = path.with_name(f".{path.name}.live0001.tmp")
    for tmp in (abandoned, running):
        tmp.write_bytes(b"half an arrays file")
    old = abandoned.stat().st_mtime - 20 * 60
    os.utime(abandoned, (old, old))
    path.unlink()
    load_dataset(root, ref)  # writes the file again
    assert path.is_file() and not abandoned.exists()
    assert running.exists()  # may be another load's, still being written
    running.unlink()
    assert _problems(root) == []
