"""What checking the caches on every read costs a dataset load (issue 24).

A warm `load_dataset` serves X and valid from the version's arrays cache
(cache/datasets/<key>.x); a load without it cuts the segments out of each log's columnar
cache (cache/columnar/<sha>/columns.bin). Both caches are checked on every read: the arrays
file's bytes against the CRC-32 in its header (seeded with what they derive from), each
columns.bin against the CRC-32 in its manifest (seeded with its object's sha256). This
benchmark times, in one run and interleaved (so the machine's load falls on both alike), each
load with the checks and with them turned off (`CHECK_READS = False`: the reads as they were
before, sizes only), best of --repeat, and prints the ratios. Nothing is asserted.

    python bench/cache_check.py --store PATH [--ref bench-windows@1] [--repeat 7]

The store needs the dataset version: `bench/dataset_load.py --store PATH` records
bench-windows there.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

from _common import machine, print_table, write_json

NAME = "cache_check"
LOADS = {"warm: arrays cache": {}, "no arrays cache: columnar caches": {"arrays_cache": False}}


def set_checks(on: bool) -> None:
    from terrainlog.datasets import arrays_cache
    from terrainlog.normalized import cache

    arrays_cache.CHECK_READS = on
    cache.CHECK_READS = on


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, required=True)
    parser.add_argument("--ref", default="bench-windows@1")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()

    from terrainlog.datasets import load_dataset

    data = load_dataset(args.store, args.ref)  # every cache built and whole
    load_dataset(args.store, args.ref, arrays_cache=False)
    samples = data.X.shape[0] * data.X.shape[2]
    best: dict[tuple[str, bool], float] = {}
    for _ in range(args.repeat):
        for label, kwargs in LOADS.items():
            for on in (True, False):
                set_checks(on)
                t0 = time.perf_counter()
                load_dataset(args.store, args.ref, **kwargs)
                took = time.perf_counter() - t0
                best[label, on] = min(best.get((label, on), float("inf")), took)
    set_checks(True)
    rows = []
    result: dict[str, Any] = {"machine": machine(), "ref": args.ref, "samples": samples}
    for label in LOADS:
        off, on = best[label, False], best[label, True]
        rows.append((label, samples / off / 1e6, samples / on / 1e6, on / off))
        result[label] = {"unchecked_s": off, "checked_s": on, "ratio": on / off}
    print_table(
        f"load_dataset {args.ref} ({samples:,} samples), best of {args.repeat}, interleaved",
        ("load", "unchecked M samples/s", "checked M samples/s", "checked / unchecked time"),
        rows,
    )
    print(f"  load average (1 min): {os.getloadavg()[0]:.2f}")
    write_json(NAME, result)


if __name__ == "__main__":
    main()
