"""Loading a dataset version into numpy, against reading the same files in the same run.

Builds a store from the shared BorealTC set (or uses --store), records two dataset versions
in it (BorealTC's 2.56 s windows with imu and wheels, from the runs that have an IMU; and the
0.3 m patches of the same runs' wheels, resampled linearly to 64 samples), and loads them with
terrainlog.datasets.load_dataset, which takes the version's index from its index cache
(cache/datasets/<key>.arrow, datasets/index_cache.py) and its arrays from its arrays cache
(cache/datasets/<key>.x, datasets/arrays_cache.py).

The first load of the windows runs with no cache at all (the cold row: it decodes the files
and writes the columnar, index and arrays caches). Then, for each version:

* arrays cache warm: X and valid read from the version's arrays file;
* arrays cache cold: the arrays file removed (untimed) before each load, which then cuts and
  resamples the segments from the columnar caches (cache/columnar/) and writes the file;
* no arrays cache: `arrays_cache=False`, the path of every load before that cache, with the
  decoded channels bounded by 256 MiB and by 1 MiB (logs then read in spans).

A baseline row loads the windows with the version's index cache removed before each load
(the index rebuilt from the Delta tables). A sample here is one time step of one segment
(segments x samples per segment); its values are samples x rows (channel fields). The
baselines read the same normalised files with NormalizedLog: read_all (every channel, whole,
one pass: samples = time steps x channels, as bench/read_normalized.py counts them) and
read_many of just imu and wheels. Diagnostic rows split a load into the index (rebuilt, or
from its cache) and the arrays (cut from the columnar caches, or from the arrays cache). Peak
memory is the tracemalloc peak (numpy's arrays and Python objects, not Arrow's or Delta's
native buffers) of one extra, untimed load. Goal: at least 5 M samples/s; the closing lines
say which loads meet it. Figures are printed and written to bench/out/dataset_load.json;
nothing is asserted.

    python bench/dataset_load.py [--borealtc PATH | --store PATH] [--repeat 3]

With --store, the two dataset versions are recorded in that store (names bench-windows and
bench-patches; recording them again when nothing changed adds nothing).
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import (
    DEFAULT_BOREALTC,
    best_of,
    best_of_prepared,
    machine,
    print_table,
    run_ingest,
    write_json,
)

NAME = "dataset_load"
WINDOWS = "bench-windows"
PATCHES = "bench-patches"
SMALL_CACHE = 1 << 20
GOAL = 5e6


def build_store(args: argparse.Namespace, tmp: Path) -> tuple[Path, dict[str, Any]]:
    if args.store is not None:
        return args.store, {"store": str(args.store)}
    if not args.borealtc.is_dir():
        raise SystemExit(f"no BorealTC set at {args.borealtc} (give --borealtc or --store)")
    print(f"building a store from {args.borealtc} ...")
    store = tmp / "store"
    r = run_ingest([args.borealtc], "husky-borealtc", store, jobs=2)
    return store, {"source": str(args.borealtc), "ingest_s": r["seconds"]}


def record_datasets(root: Path) -> dict[str, str]:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.store import Store

    store = Store.open(root)
    with_imu = ("channels has imu",)
    windows = DatasetSpec(kind="window", filters=with_imu, channels=("imu", "wheels"))
    patches = DatasetSpec(kind="patch", filters=with_imu, channels=("wheels",), length=64)
    return {
        "windows": create_dataset(store, WINDOWS, windows).version.ref,
        "patches": create_dataset(store, PATCHES, patches).version.ref,
    }


def files_of(root: Path, ref: str) -> list[Path]:
    """The normalised files of the logs the dataset's segments come from."""
    from terrainlog.datasets import load_index
    from terrainlog.store import Store

    store = Store.open(root)
    _info, index = load_index(store, ref)
    shas = index.frame.drop_duplicates("log_id")["object_sha256"].tolist()
    return [Path(str(store.objects.path_of(sha))) for sha in shas]


def read_all(paths: list[Path]) -> tuple[int, int]:
    from terrainlog.normalized import NormalizedLog

    samples = values = 0
    for path in paths:
        with NormalizedLog(path) as log:
            for read in log.read_all().values():
                samples += read.values.shape[1]
                values += read.values.size
    return samples, values


def read_many(paths: list[Path], channels: list[str]) -> tuple[int, int]:
    from terrainlog.normalized import NormalizedLog

    samples = values = 0
    for path in paths:
        with NormalizedLog(path) as log:
            for read in log.read_many(dict.fromkeys(channels)).values():
                samples += read.values.shape[1]
                values += read.values.size
    return samples, values


def load(
    root: Path, ref: str, cache_bytes: int = 256 << 20, *, arrays_cache: bool = True
) -> tuple[int, int, int]:
    """(samples, values, bytes of X and valid) of one load."""
    from terrainlog.datasets import load_dataset

    data = load_dataset(root, ref, cache_bytes=cache_bytes, arrays_cache=arrays_cache)
    samples = data.X.shape[0] * data.X.shape[2]
    return samples, data.X.size, data.X.nbytes + data.valid.nbytes


def remove_arrays_cache(root: Path, ref: str) -> Callable[[], None]:
    """A function that removes the version's arrays cache file."""
    from terrainlog.datasets.arrays_cache import arrays_path
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.store import Store

    store = Store.open(root)
    path = arrays_path(store, Catalog(store).resolve(ref))
    return lambda: path.unlink(missing_ok=True)


def without_index_cache(root: Path, ref: str, cache_bytes: int) -> tuple[int, int, int]:
    """A load with the version's index cache removed first: it rebuilds the index from the
    tables (and caches it again), as every load did before the index cache."""
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.datasets.index_cache import cache_path
    from terrainlog.store import Store

    store = Store.open(root)
    cache_path(store, Catalog(store).resolve(ref)).unlink(missing_ok=True)
    return load(root, ref, cache_bytes)


def index_from_cache(root: Path, ref: str) -> int:
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.datasets.index_cache import load_cached
    from terrainlog.store import Store

    store = Store.open(root)
    cached = load_cached(store, Catalog(store).resolve(ref))
    assert cached is not None, "the loads before this one cache the index"
    return int(cached.table.num_rows)


def index_only(root: Path, ref: str) -> int:
    from terrainlog.datasets import load_index

    return len(load_index(root, ref)[1].frame)


def arrays_only(root: Path, ref: str) -> Callable[[], int]:
    """Reading the arrays of an index built beforehand (not timed)."""
    from terrainlog.datasets import load_index
    from terrainlog.datasets.arrays import Layout, read_segments
    from terrainlog.store import Store

    store = Store.open(root)
    info, index = load_index(store, ref)
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    return lambda: read_segments(store, index.frame, layout)[0].shape[0]


def arrays_from_cache(root: Path, ref: str) -> Callable[[], int]:
    """Reading the arrays from the version's arrays cache, its index loaded beforehand."""
    from terrainlog.datasets.arrays import Layout
    from terrainlog.datasets.arrays_cache import arrays_path, derivation, read_arrays
    from terrainlog.datasets.catalog import Catalog
    from terrainlog.datasets.index_cache import load_cached
    from terrainlog.store import Store

    store = Store.open(root)
    info = Catalog(store).resolve(ref)
    cached = load_cached(store, info)
    assert cached is not None, "the loads before this one cache the index"
    layout = Layout(info.channel_names, info.length, info.spec.dtype)
    path = arrays_path(store, info)

    def read() -> int:
        derived_from = derivation(store, cached.table, layout, info.resample)
        found = None if derived_from is None else read_arrays(path, derived_from)
        assert found is not None, "the loads before this one cache the arrays"
        return int(found[0].shape[0])

    return read


def traced_peak(fn: Callable[[], Any]) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


Row = tuple[str, int, int, float, int | None]


def load_rows(root: Path, kind: str, ref: str, repeat: int) -> tuple[list[Row], dict[str, Any]]:
    """The warm, cold and uncached loads of one version: table rows and their JSON."""
    rows: list[Row] = []
    runs: dict[str, Any] = {}
    variants: list[tuple[str, Callable[[], Any], Callable[[], Any]]] = [
        ("arrays cache warm", lambda: None, lambda: load(root, ref)),
        ("arrays cache cold", remove_arrays_cache(root, ref), lambda: load(root, ref)),
    ]
    for cache in (256 << 20, SMALL_CACHE):
        variants.append(
            (
                f"no arrays cache, cache {cache >> 20} MiB",
                lambda: None,
                functools.partial(load, root, ref, cache, arrays_cache=False),
            )
        )
    for name, prepare, fn in variants:
        t, (samples, values, result_bytes) = best_of_prepared(repeat, prepare, fn)
        prepare()
        peak = traced_peak(fn)
        label = f"load_dataset {kind}, {name}"
        rows.append((label, samples, values, t, peak))
        runs[label] = {
            "ref": ref,
            "seconds": t,
            "samples": samples,
            "values": values,
            "samples_per_s": samples / t,
            "values_per_s": values / t,
            "peak_traced_bytes": peak,
            "result_bytes": result_bytes,
        }
    return rows, runs


def verdict(runs: dict[str, Any], kinds: list[str]) -> list[str]:
    """A line per version: which of its loads meet the goal."""
    lines = []
    for kind in kinds:
        mine = {k: v for k, v in runs.items() if k.startswith(f"load_dataset {kind}, ")}
        parts = [
            f"{label.split(', ', 1)[1]} {run['samples_per_s'] / 1e6:.1f} M/s "
            f"({'met' if run['samples_per_s'] >= GOAL else 'not met'})"
            for label, run in mine.items()
        ]
        lines.append(f"  goal >= {GOAL / 1e6:.0f} M samples/s, {kind}: " + "; ".join(parts))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC, help="BorealTC folder")
    parser.add_argument("--store", type=Path, help="use this existing store (datasets are added)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per row; the best counts")
    parser.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()), help="scratch")
    args = parser.parse_args()

    result: dict[str, Any] = {"machine": machine(), "args": vars(args)}
    with tempfile.TemporaryDirectory(prefix="terrainlog-bench-", dir=args.tmp) as scratch:
        root, result["store"] = build_store(args, Path(scratch))
        refs = record_datasets(root)
        paths = files_of(root, refs["windows"])
        r = args.repeat
        t_all, (all_samples, all_values) = best_of(r, lambda: read_all(paths))
        t_many, (many_samples, many_values) = best_of(
            r, lambda: read_many(paths, ["imu", "wheels"])
        )
        rows: list[Row] = []
        runs: dict[str, Any] = {}
        # Cold: no cache of any kind yet, so this load decodes the files and writes them all.
        shutil.rmtree(root / "cache", ignore_errors=True)
        t_cold, (c_samples, c_values, _b) = best_of(1, lambda: load(root, refs["windows"]))
        rows.append(
            ("load_dataset windows, cold (builds every cache)", c_samples, c_values, t_cold, None)
        )
        runs["cold"] = {
            "seconds": t_cold,
            "samples": c_samples,
            "samples_per_s": c_samples / t_cold,
        }
        for kind, ref in refs.items():
            kind_rows, kind_runs = load_rows(root, kind, ref, r)
            rows += kind_rows
            runs |= kind_runs
        t_rebuild, (rb_samples, rb_values, _b) = best_of(
            r, lambda: without_index_cache(root, refs["windows"], 256 << 20)
        )
        rows.append(
            (
                "baseline: windows, index rebuilt (no index cache)",
                rb_samples,
                rb_values,
                t_rebuild,
                None,
            )
        )
        runs["windows, index rebuilt"] = {
            "seconds": t_rebuild,
            "samples_per_s": rb_samples / t_rebuild,
        }
        diag: dict[str, float] = {}
        for kind, ref in refs.items():
            warm = runs[f"load_dataset {kind}, arrays cache warm"]
            n, v = warm["samples"], warm["values"]
            t_index, _ = best_of(r, functools.partial(index_only, root, ref))
            t_cached_index, _ = best_of(r, functools.partial(index_from_cache, root, ref))
            t_arrays, _ = best_of(r, arrays_only(root, ref))
            t_arrays_cached, _ = best_of(r, arrays_from_cache(root, ref))
            for name, t in (
                ("index rebuilt + hash", t_index),
                ("index from its cache", t_cached_index),
                ("arrays cut from the columnar caches", t_arrays),
                ("arrays from the arrays cache", t_arrays_cached),
            ):
                rows.append((f"  diag: {kind}, {name}", n, v, t, None))
                diag[f"{kind}, {name}"] = t
        rows.append(("baseline: read_all, same files", all_samples, all_values, t_all, None))
        rows.append(("baseline: read_many imu+wheels", many_samples, many_values, t_many, None))

    print_table(
        f"load a dataset version, best of {args.repeat}; sample = one time step of one segment "
        "(baselines: of one channel); goal >= 5 M samples/s",
        ["", "samples", "samples/s", "values/s", "seconds", "x read_all s", "peak MB"],
        [
            (name, n, n / t, v / t, t, t / t_all, "-" if peak is None else peak / 1e6)
            for name, n, v, t, peak in rows
        ],
    )
    start_load = result["machine"]["load_average"][0]
    print(
        f"  load average (1 min): {start_load:.2f} at the start, "
        f"{os.getloadavg()[0]:.2f} at the end"
    )
    windows = runs["load_dataset windows, arrays cache warm"]
    print(
        f"  {len(paths)} logs; windows: {refs['windows']}, X {windows['result_bytes'] / 1e6:.1f} "
        f"MB; peak = tracemalloc peak of one load (X included)"
    )
    print("\n".join(verdict(runs, list(refs))))
    result.update(
        {
            "datasets": refs,
            "files": len(paths),
            "loads": runs,
            "diag_s": diag,
            "index_rebuilt_s": t_rebuild,
            "read_all": {"seconds": t_all, "samples": all_samples, "values": all_values},
            "read_many_imu_wheels": {
                "seconds": t_many,
                "samples": many_samples,
                "values": many_values,
            },
            "goal_samples_per_s": GOAL,
        }
    )
    write_json(NAME, result)


if __name__ == "__main__":
    main()
