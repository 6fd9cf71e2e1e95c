"""The ingest CLI as a user runs it, against the I/O floor, into an empty store and a grown one.

`terrainlog ingest BOREALTC --profile husky-borealtc --store S --no-progress` is run as a fresh
process (interpreter start, imports, Store.open, discovery, ingest, commits, summary) and
timed in wall time, (a) into a store that does not exist yet and (b) into a copy of a store
that already holds `--store-size` x the BorealTC set (N x 72 logs, their segments and source
labels, and N x `--events-per-x` label events). The floor is `ingest_throughput.py`'s,
measured in this process in the same run: parse every CSV with the fastest reader plus write
the normalised output's message bytes with the mcap writer.

    ratio = CLI wall seconds / floor seconds        (goal: at most 2, at 1x and at Nx)

`--baseline-tree DIR` runs the same CLI with the terrainlog package found in DIR (for example
`git archive REV terrainlog schemas | tar -x -C DIR`) beside this tree (or the package in
`--tree DIR`), in turn, on the same stores. Figures are printed, never asserted.

    python bench/ingest_cli.py --store-size 10 --repeat 2                # quick
    python bench/ingest_cli.py --store-size 100 --grown /var/tmp/g100    # kept for the next run
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import DEFAULT_BOREALTC, machine, print_table, write_json
from ingest_throughput import INFO_READER, floor_parse_csv, floor_write_objects, settle

NAME = "ingest_cli"
PROFILE = "husky-borealtc"
COPIES_PER_CALL = 10  # BorealTC copies per growth ingest (720 logs per CLI call)


# --------------------------------------------------------------------------- growing a store


def grow(  # noqa: PLR0917
    borealtc: Path, store: Path, size: int, events_per_x: int, work: Path, tree: Path | None
) -> dict[str, Any]:
    """Make `store` hold `size` x the BorealTC set under new run numbers, plus label events.

    Each copy's CSV files carry one more line end than the shared ones (the same rows,
    another sha256), so that the measured ingest of the shared set finds none of its sources
    already stored; the copies are hard links to that one changed set, named with a new run
    number per copy (`ICE/imu_00711.csv` is run 711 of copy 7), so every copy is a new log.
    The logs come in by the real CLI, COPIES_PER_CALL copies per process; the events in
    commits of 1,000 (`append_events`, in this process). The CLI calls use the package of
    `tree` (the baseline's, where one is given: a store that both trees read).
    """
    started = time.perf_counter()
    changed = work / "changed"
    originals = sorted(borealtc.glob("*/*.csv"))
    for src in originals:
        dst = changed / src.parent.name / src.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(src.read_bytes() + b"\n")
    calls = []
    for first in range(0, size, COPIES_PER_CALL):
        batch = work / f"copies-{first}"
        for copy in range(first, min(size, first + COPIES_PER_CALL)):
            for src in changed.glob("*/*.csv"):
                kind, _, run = src.stem.partition("_")
                dst = batch / src.parent.name / f"{kind}_{copy + 1:03d}{run}.csv"
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.link(src, dst)
        t0 = time.perf_counter()
        done = cli(["ingest", str(batch), "--profile", PROFILE, "--store", str(store)], tree)
        calls.append(time.perf_counter() - t0)
        if done.returncode != 0:
            raise SystemExit(f"growth ingest failed: {done.stderr.strip()[-600:]}")
        shutil.rmtree(batch)
        print(
            f"  grown to {min(size, first + COPIES_PER_CALL)}x: {calls[-1]:.1f} s "
            f"(load {os.getloadavg()[0]:.1f})",
            flush=True,
        )
    shutil.rmtree(changed)
    events = add_events(store, size * events_per_x)
    info = {
        "size": size,
        "logs": count_logs(store),
        "events": events,
        "growth_ingest_s": calls,
        "seconds": time.perf_counter() - started,
    }
    print(f"  grown store: {info['logs']} logs, {events} label events in {info['seconds']:.0f} s")
    return info


def add_events(root: Path, count: int, per_commit: int = 1000) -> int:
    """`count` human label events on the store's window segments, `per_commit` a commit."""
    from terrainlog.labels import LabelEvent, append_events
    from terrainlog.store import Store

    store = Store.open(root)
    segments = store.segments.read(columns=["segment_id", "kind"]).to_pylist()
    ids = sorted(r["segment_id"] for r in segments if r["kind"] == "window")
    terrains = ("asphalt", "snow", "ice", "flooring", "sandy_loam")
    for first in range(0, count, per_commit):
        events = [
            LabelEvent(ids[(7919 * n) % len(ids)], terrains[n % len(terrains)], f"user{n % 3}")
            for n in range(first, min(count, first + per_commit))
        ]
        append_events(store, events)
    return count


def key_index(root: Path, tree: Path | None) -> str:
    """Untimed: bring the grown store's key indexes (cache/keys, store/keyindex.py) up to
    its tables with the package of `tree`, as that tree's own growth ingests leave them (a
    store grown by an older tree has none; one grown by this tree has them up to its last
    few commits). A package without key indexes does nothing and says so."""
    code = (
        "import sys\n"
        "from terrainlog.store import Store\n"
        "try:\n    import terrainlog.store.keyindex\nexcept ImportError:\n"
        "    print('no key index in this package'); sys.exit()\n"
        f"store = Store.open({str(root)!r})\n"
        "for table, column in (('logs', 'log_id'), ('segments', 'segment_id'),"
        " ('labels', 'event_id')):\n"
        "    getattr(store, table).present(column, [''])\n"
        "print('key indexes up to date')\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env=child_env(tree),
        cwd=tempfile.gettempdir(),
    )
    print(f"  grown store: {done.stdout.strip()}")
    return done.stdout.strip()


def count_logs(root: Path) -> int:
    from terrainlog.store import Store

    return len(Store.open(root).log_ids())


def clone(grown: Path, target: Path) -> None:
    """A copy of the grown store to ingest into: objects hard-linked (content-addressed,
    never written in place), everything else copied."""

    def link_objects(src: str, dst: str) -> None:
        if (os.sep + "objects" + os.sep) in src[len(str(grown)) :]:
            os.link(src, dst)
        else:
            shutil.copy2(src, dst)

    shutil.copytree(grown, target, copy_function=link_objects, symlinks=True)


# --------------------------------------------------------------------------- timing


PYCACHE: dict[str, Path] = {}  # where the children keep their bytecode (set by main)


def child_env(tree: Path | None) -> dict[str, str]:
    """The environment of a timed child: the package of `tree` first on the path, and the
    bytecode of every module cached under the scratch folder (as an installed package has
    it), even where PYTHONDONTWRITEBYTECODE is set; nothing is written into the trees."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if "prefix" in PYCACHE:
        env["PYTHONPYCACHEPREFIX"] = str(PYCACHE["prefix"] / (tree.name if tree else "tree"))
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    return env


def cli(argv: list[str], tree: Path | None = None) -> subprocess.CompletedProcess[str]:
    """`python -m terrainlog ARGV` in a fresh process (with the package of `tree` first)."""
    env = child_env(tree)
    return subprocess.run(
        [sys.executable, "-m", "terrainlog", *argv, "--no-progress"],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=tempfile.gettempdir(),
    )


def timed_ingest(borealtc: Path, store: Path, tree: Path | None) -> dict[str, Any]:
    settle()
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    before = os.times()
    done = cli(["ingest", str(borealtc), "--profile", PROFILE, "--store", str(store)], tree)
    wall = time.perf_counter() - t0
    after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    last = (done.stdout.strip().splitlines() or [""])[-1]
    if done.returncode != 0 or not last.startswith("72 ingested"):
        where = tree or "this tree"
        raise SystemExit(f"ingest into {store} ({where}): {last} {done.stderr[-600:]}")
    return {"seconds": wall, "cpu_s": cpu, "load": load, "summary": last}


def startup(tree: Path | None, code: str) -> float:
    env = child_env(tree)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tempfile.gettempdir())
    return time.perf_counter() - t0


def package_of(tree: Path | None) -> str:
    env = child_env(tree)
    return subprocess.run(
        [sys.executable, "-c", "import terrainlog; print(terrainlog.__file__)"],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=tempfile.gettempdir(),
    ).stdout.strip()


def floor(files: list[Path], objects: list[str], tmp: Path) -> dict[str, Any]:
    settle()
    parse = floor_parse_csv(files)
    write_s, write_cpu, messages, payload = floor_write_objects(objects, tmp)
    reader = min((k for k in parse if k != INFO_READER), key=lambda k: parse[k][0])
    return {
        "parse_s": parse[reader][0],
        "parse_cpu_s": parse[reader][1],
        "parse_reader": reader,
        "write_s": write_s,
        "write_cpu_s": write_cpu,
        "write_messages": messages,
        "write_payload_bytes": payload,
    }


def objects_of(root: Path) -> list[str]:
    from terrainlog.store import Store

    store = Store.open(root)
    return [
        str(store.objects.path_of(r["object_sha256"]))
        for r in store.logs.read(columns=["object_sha256"]).to_pylist()
    ]


# --------------------------------------------------------------------------- main


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store-size", type=int, default=100, help="grown store, in x BorealTC")
    parser.add_argument("--events-per-x", type=int, default=200, help="label events per x")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each; best counts")
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()))
    parser.add_argument(
        "--grown", type=Path, default=None, help="keep the grown store here (reused if there)"
    )
    parser.add_argument("--baseline-tree", type=Path, default=None)
    parser.add_argument(
        "--tree", type=Path, default=None, help="the package of DIR as 'this tree' (default: ours)"
    )
    args = parser.parse_args()
    root: Path = args.borealtc.resolve()
    if not root.is_dir():
        raise SystemExit(f"no BorealTC set at {root} (give --borealtc PATH)")
    from terrainlog.ingest import discover
    from terrainlog.profiles import load_profile

    files = sorted(p for log in discover([root], load_profile(PROFILE)) for p in log.files())
    trees: dict[str, Path | None] = {"this tree": args.tree.resolve() if args.tree else None}
    if args.baseline_tree is not None:
        trees = {"baseline": args.baseline_tree.resolve(), **trees}
    scratch = Path(tempfile.mkdtemp(prefix="ingest-cli-", dir=args.tmp))
    PYCACHE["prefix"] = scratch / "pycache"
    result: dict[str, Any] = {
        "machine": machine(),
        "args": {k: str(v) for k, v in vars(args).items()},
        "packages": {name: package_of(tree) for name, tree in trees.items()},
        "load_start": os.getloadavg(),
    }
    for name, where in result["packages"].items():
        print(f"{name}: {where}")
    try:
        grown = args.grown or scratch / "grown"
        note = grown.parent / f"{grown.name}.bench.json"
        reuse = note.is_file() and grown.is_dir()  # a note without its store: grown again
        if reuse and json.loads(note.read_text()).get("size") == args.store_size:
            result["grown"] = json.loads(note.read_text())
            logs = result["grown"]["logs"]
            print(f"reusing the {args.store_size}x store at {grown}: {logs} logs")
        else:
            shutil.rmtree(grown, ignore_errors=True)
            print(f"growing a {args.store_size}x store at {grown}", flush=True)
            result["grown"] = grow(
                root, grown, args.store_size, args.events_per_x, scratch, args.baseline_tree
            )
            note.write_text(json.dumps(result["grown"]) + "\n")
        result["key_index"] = key_index(grown, trees[list(trees)[-1]])
        result["runs"] = measure(args, root, files, grown, trees, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    result["load_end"] = os.getloadavg()
    report(result, args.store_size, list(trees))
    write_json(NAME, result)
    return 0


def measure(  # noqa: PLR0917
    args: argparse.Namespace,
    root: Path,
    files: list[Path],
    grown: Path,
    trees: dict[str, Path | None],
    scratch: Path,
) -> dict[str, Any]:
    """Every (tree, store) ingest and the floor once per repeat, in turn, so that the load
    of the machine weighs on each alike."""
    runs: dict[str, Any] = {"floor": [], "start-up": {}}
    for tree in trees.values():  # untimed: bytecode written, the sources in the page cache
        cli(["ingest", str(root), "--profile", PROFILE, "--store", str(scratch / "warm")], tree)
        shutil.rmtree(scratch / "warm")
    objects: list[str] = []
    for rep in range(args.repeat):
        for tree_name, tree in trees.items():
            for store_name in ("empty store", f"{args.store_size}x store"):
                target = scratch / "target"
                if store_name != "empty store":
                    clone(grown, target)
                r = timed_ingest(root, target, tree)
                if not objects:  # the floor writes these messages again: kept aside
                    kept = scratch / "floor-objects"
                    kept.mkdir()
                    for i, path in enumerate(objects_of(target)):
                        objects.append(str(kept / f"{i}.mcap"))
                        os.link(path, objects[-1])
                shutil.rmtree(target)
                runs.setdefault(tree_name, {}).setdefault(store_name, []).append(r)
                print(
                    f"  run {rep + 1}, {tree_name}, {store_name}: {r['seconds']:.2f} s wall, "
                    f"CPU {r['cpu_s']:.2f} s (load {r['load']:.1f})",
                    flush=True,
                )
            code = {
                "python -c pass": "pass",
                "import terrainlog.cli": "import terrainlog.cli",
            }
            for label, c in code.items():
                runs["start-up"].setdefault(tree_name, {}).setdefault(label, []).append(
                    startup(tree, c)
                )
        f = floor(files, objects, scratch)
        runs["floor"].append(f)
        print(f"  floor run {rep + 1}: parse {f['parse_s']:.2f} s, write {f['write_s']:.2f} s")
    return runs


def report(result: dict[str, Any], size: int, trees: list[str]) -> None:
    runs = result["runs"]
    floors = runs["floor"]
    floor_s = min(f["parse_s"] for f in floors) + min(f["write_s"] for f in floors)
    floor_cpu = min(f["parse_cpu_s"] for f in floors) + min(f["write_cpu_s"] for f in floors)
    stores = ("empty store", f"{size}x store")
    summary: dict[str, Any] = {"floor_s": floor_s, "floor_cpu_s": floor_cpu}
    rows = []
    for tree in trees:
        best = {s: min(r["seconds"] for r in runs[tree][s]) for s in stores}
        cpu = {s: min(r["cpu_s"] for r in runs[tree][s]) for s in stores}
        summary[tree] = {
            s: {
                "seconds": best[s],
                "cpu_s": cpu[s],
                "ratio": best[s] / floor_s,
                "cpu_ratio": cpu[s] / floor_cpu,
            }
            for s in stores
        }
        rows.append(
            (
                f"CLI ingest, {tree}: wall s",
                best[stores[0]],
                best[stores[1]],
                best[stores[1]] / best[stores[0]],
            )
        )
        rows.append(
            (
                f"CLI ingest, {tree}: ratio to floor",
                best[stores[0]] / floor_s,
                best[stores[1]] / floor_s,
                "",
            )
        )
        rows.append(
            (
                f"CLI ingest, {tree}: CPU s (ratio)",
                f"{cpu[stores[0]]:.2f} ({cpu[stores[0]] / floor_cpu:.2f})",
                f"{cpu[stores[1]]:.2f} ({cpu[stores[1]] / floor_cpu:.2f})",
                cpu[stores[1]] / cpu[stores[0]],
            )
        )
        for label, times in runs["start-up"][tree].items():
            rows.append((f"  start-up, {tree}: {label}", min(times), "", ""))
    rows.append(("floor: parse + mcap write (in-process)", floor_s, floor_s, ""))
    rows.append(("  floor CPU s", floor_cpu, floor_cpu, ""))
    result["summary"] = summary
    grown = result["grown"]
    loads = [r["load"] for t in trees for s in stores for r in runs[t][s]]
    print_table(
        f"CLI ingest of BorealTC (72 logs), best of {len(floors)}; the {size}x store holds "
        f"{grown['logs']} logs and {grown['events']} label events; load average "
        f"{min(loads):.1f}-{max(loads):.1f} during the runs (2 cores)",
        ["", "empty store", f"{size}x store", f"{size}x / empty"],
        rows,
    )


if __name__ == "__main__":
    raise SystemExit(main())
