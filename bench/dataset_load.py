"""Loading a dataset version into numpy, against reading the same files in the same run.

Builds a store from the shared BorealTC set (or uses --store), records two dataset versions
in it (BorealTC's 2.56 s windows with imu and wheels, from the runs that have an IMU; and the
0.3 m patches of the same runs' wheels, resampled linearly to 64 samples), and loads them with
terrainlog.datasets.load_dataset, which rebuilds the index from the tables at the recorded
Delta versions, checks its sha256 and reads every log once, slicing all its segments.

The first load of the windows runs with no columnar cache (cache/columnar/, built by that
load: the cold row) and no index cache (cache/datasets/, datasets/index_cache.py); the timed
loads after it read the caches. A baseline row loads the windows with the version's index
cache removed before each load (the index rebuilt from the tables, as before the cache).

A sample here is one time step of one segment (segments x samples per segment); its values
are samples x rows (channel fields). The baselines read the same normalised files with
NormalizedLog: read_all (every channel, whole, one pass: samples = time steps x channels, as
bench/read_normalized.py counts them) and read_many of just imu and wheels. Peak memory is
the tracemalloc peak (numpy's arrays and Python objects, not Arrow's or Delta's native
buffers) of one extra, untimed load per cache limit. Goal: at least 5 M samples/s. Figures are
printed and written to bench/out/dataset_load.json; nothing is asserted.

    python bench/dataset_load.py [--borealtc PATH | --store PATH] [--repeat 3]

With --store, the two dataset versions are recorded in that store (names bench-windows and
bench-patches; recording them again when nothing changed adds nothing).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, best_of, machine, print_table, run_ingest, write_json

NAME = "dataset_load"
WINDOWS = "bench-windows"
PATCHES = "bench-patches"
SMALL_CACHE = 1 << 20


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
    return [store.objects.path_of(sha) for sha in shas]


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


def load(root: Path, ref: str, cache_bytes: int) -> tuple[int, int, int]:
    """(samples, values, bytes of X and valid) of one load."""
    from terrainlog.datasets import load_dataset

    data = load_dataset(root, ref, cache_bytes=cache_bytes)
    samples = data.X.shape[0] * data.X.shape[2]
    return samples, data.X.size, data.X.nbytes + data.valid.nbytes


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
    return cached.table.num_rows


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


def traced_peak(fn: Callable[[], Any]) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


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
        rows: list[tuple[str, int, int, float, int | None]] = []
        runs: dict[str, Any] = {}
        # Cold: no columnar cache yet, so this load decodes the files and writes the caches.
        shutil.rmtree(root / "cache", ignore_errors=True)
        t_cold, (c_samples, c_values, _b) = best_of(
            1, lambda: load(root, refs["windows"], 256 << 20)
        )
        rows.append(
            ("load_dataset windows, cold (builds caches)", c_samples, c_values, t_cold, None)
        )
        runs["cold"] = {
            "seconds": t_cold,
            "samples": c_samples,
            "samples_per_s": c_samples / t_cold,
        }
        for kind, ref in refs.items():
            for cache in (256 << 20, SMALL_CACHE):
                t, (samples, values, result_bytes) = best_of(
                    r, lambda ref=ref, cache=cache: load(root, ref, cache)
                )
                peak = traced_peak(lambda ref=ref, cache=cache: load(root, ref, cache))
                label = f"load_dataset {kind}, cache {cache >> 20} MiB"
                rows.append((label, samples, values, t, peak))
                runs[label] = {
                    "ref": ref,
                    "cache_bytes": cache,
                    "seconds": t,
                    "samples": samples,
                    "values": values,
                    "samples_per_s": samples / t,
                    "values_per_s": values / t,
                    "peak_traced_bytes": peak,
                    "result_bytes": result_bytes,
                }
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
        windows = runs["load_dataset windows, cache 256 MiB"]
        w_samples, w_values = windows["samples"], windows["values"]
        t_index, _ = best_of(r, lambda: index_only(root, refs["windows"]))
        t_arrays, _ = best_of(r, arrays_only(root, refs["windows"]))
        t_cached_index, _ = best_of(r, lambda: index_from_cache(root, refs["windows"]))
        rows.append(("  diag: windows, index rebuilt + hash", w_samples, w_values, t_index, None))
        rows.append(
            ("  diag: windows, index from its cache", w_samples, w_values, t_cached_index, None)
        )
        rows.append(("  diag: windows, arrays only", w_samples, w_values, t_arrays, None))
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
    print(
        f"  {len(paths)} logs; windows: {refs['windows']}, X {windows['result_bytes'] / 1e6:.1f} "
        f"MB; peak = tracemalloc peak of one load (X included)"
    )
    result.update(
        {
            "datasets": refs,
            "files": len(paths),
            "loads": runs,
            "diag_index_s": t_index,
            "diag_cached_index_s": t_cached_index,
            "index_rebuilt_s": t_rebuild,
            "diag_arrays_s": t_arrays,
            "read_all": {"seconds": t_all, "samples": all_samples, "values": all_values},
            "read_many_imu_wheels": {
                "seconds": t_many,
                "samples": many_samples,
                "values": many_values,
            },
            "goal_samples_per_s": 5e6,
        }
    )
    write_json(NAME, result)


if __name__ == "__main__":
    main()
