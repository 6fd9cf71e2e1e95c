"""Puppy II's per-step pipelines (seed 004) beside MiniRocket, run-wise, on SYNTHETIC
quadruped logs and on BorealTC; the sensor-group ablation; RC against ELM on few channels.

Simulated quadruped: one terrain per run (as Puppy II's trials), the preset's runs per
terrain at 50 Hz, cut into 7.5 s windows (the seed's ~375-sample parts), each labelled by
the simulator's per-sample truth (`truth_label_events`), as a dataset with step targets
split into 3 folds by run. BorealTC (../shared/data/borealtc, when present): 10 s windows
of the wheels (the MIXED run has no IMU; its steps carry its per-row labels), folds by run.

Tables (step accuracy: % of labelled time steps right on held-out folds, the seed's score;
segment accuracy beside it):
1. LR / ELM / RC / RC-SFA / SFA2 with and without CMA-ES (tuned on inner folds of each
   fold's training runs), and MiniRocket on the same windows (each step takes its window's
   class), on the simulator's `minimal` group and on BorealTC's wheels (CMA-ES rows on
   BorealTC with --full only: its two hours of 100 Hz steps make each search long).
2. The simulator's sensor groups (touch, joints, imu = accelerometer and gyroscope, leg,
   agt, minimal) for LR, ELM and RC: the seed's table III, and its table V for RC-SFA and
   SFA2.
3. RC minus ELM on touch (4 rows) and on minimal, with defaults and tuned by CMA-ES: the
   seed found RC about 10 points ahead on touch and both about equal on minimal. Printed
   as measured, whichever way it comes out, with the verdict in words.
4. Whole runs as sequences (`run_sequences`: a run's windows joined, runs of their own
   lengths, NaN past each end): the five pipelines with default parameters, trained and
   scored per step on whole held-out runs, on both data sets.

Every table is written to bench/results/puppy.md as soon as it is measured (with the load
average beside it), the figures as JSON to bench/out/puppy_pipelines.json at the end.

    python bench/puppy_pipelines.py                    # quick: ~15 min on 2 cores, no
                                                       # CMA-ES on BorealTC
    python bench/puppy_pipelines.py --preset halfhour  # within 30 min: CMA-ES on BorealTC
                                                       # with 2 generations, 3 folds
    python bench/puppy_pipelines.py --preset full      # more runs, longer, more generations
    python bench/puppy_pipelines.py --no-borealtc      # the simulator only
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: threads only contend
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from _common import BENCH, DEFAULT_BOREALTC, machine, print_table, run_ingest, write_json

TERRAINS = ("asphalt", "ice", "grass", "sand")
_TOUCH = "taxels/*.normal_0"  # one tactile signal per foot, as Puppy II's four
_JOINTS = "joints/*.position"
_AGT = "imu/linear_acceleration.*,imu/angular_velocity.*"  # no orientation: it drifts per run
GROUPS = {  # the seed's table II, as far as the simulator has the sensors
    "touch": _TOUCH,
    "joints": _JOINTS,
    "imu": _AGT,
    "leg": f"{_TOUCH},{_JOINTS}",
    "agt": f"{_TOUCH},{_AGT}",
    "minimal": f"{_TOUCH},{_JOINTS},{_AGT}",
}
PUPPY = ("puppy-lr", "puppy-elm", "puppy-rc", "puppy-rc-sfa", "puppy-sfa2")
SUPERVISED = ("puppy-lr", "puppy-elm", "puppy-rc")


@dataclass(frozen=True)
class Preset:
    runs: int  # per terrain
    duration_s: float
    generations: int
    nodes: int
    borealtc_generations: int  # CMA-ES on BorealTC (its ~2 h of 100 Hz steps: long); 0: none
    borealtc_folds: int


PRESETS = {
    "quick": Preset(3, 45.0, 3, 100, borealtc_generations=0, borealtc_folds=5),
    "halfhour": Preset(2, 45.0, 2, 100, borealtc_generations=1, borealtc_folds=3),
    "full": Preset(5, 90.0, 10, 200, borealtc_generations=10, borealtc_folds=5),
    "smoke": Preset(2, 16.0, 1, 20, borealtc_generations=0, borealtc_folds=3),  # code paths
}
RESULTS = BENCH / "results" / "puppy.md"


class Report:
    """The markdown results file, rewritten after every table."""

    def __init__(self, path: Path, preset_name: str, preset: Preset) -> None:
        self.path = path
        self.started = time.perf_counter()
        self.parts: dict[str, str] = {}
        self.parts["head"] = "# bench/puppy_pipelines.py: results\n"
        self.parts["about"] = (
            f"Written by `python bench/puppy_pipelines.py --preset {preset_name}` on "
            f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; preset {preset}; "
            f"{os.cpu_count()} CPUs; commit {machine()['git_commit']}. "
            "SYNTHETIC rows come from the simulator, not from a robot.\n"
        )

    def table(
        self, title: str, header: list[str], rows: list[list[Any]], note: str = "", key: str = ""
    ) -> None:
        """Print and write a table; a later table with the same `key` replaces it."""
        print_table(title, header, rows)
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
        lines = [f"## {title}\n", "| " + " | ".join(header) + " |"]
        lines.append("|" + "---|" * len(header))
        lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        elapsed = time.perf_counter() - self.started
        lines.append(f"\n(load average {load} when written; {elapsed / 60:.1f} min into the run)")
        if note:
            lines.append(f"\n{note}")
        self.text(key or title, "\n".join(lines) + "\n")

    def text(self, key: str, text: str) -> None:
        """Add (or replace) a part and write the file."""
        self.parts[key] = text
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text("\n".join(self.parts.values()))


def _register() -> None:
    """Merge the puppy pipelines and their trusted types, where the registry does not yet."""
    from terrainlog.models import persist, registry
    from terrainlog.models.puppy import TRUSTED_TYPES
    from terrainlog.models.puppy_registry import PUPPY_PIPELINES

    for name, spec in PUPPY_PIPELINES.items():
        registry.PIPELINES.setdefault(name, spec)
    if not set(TRUSTED_TYPES) <= set(persist.TRUSTED_TYPES):
        persist.TRUSTED_TYPES = (*persist.TRUSTED_TYPES, *TRUSTED_TYPES)


def simulated_store(work: Path, preset: Preset) -> tuple[Any, str]:
    """Single-terrain quadruped runs ingested, 7.5 s windows labelled by the truth."""
    from terrainlog.cli import main
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.datasets.steps import StepTruth, truth_label_events
    from terrainlog.labels.events import append_events
    from terrainlog.segment.spec import WindowSpec
    from terrainlog.segment.stored import segment_stored
    from terrainlog.simulate import load_truth, simulate
    from terrainlog.store import Store

    root = work / "sim-store"
    truths: dict[str, StepTruth] = {}
    for t, terrain in enumerate(TERRAINS):
        for run in range(preset.runs):
            name = f"sim-quad-{terrain}-{run}"
            log = simulate(
                work / "sim" / name,
                robot="quadruped",
                duration_s=preset.duration_s,
                rate_hz=50.0,
                terrains=[terrain],
                seed=100 * t + run,
                name=name,
            )
            truth = load_truth(log)
            truths[name] = StepTruth(truth.time_ns, truth.terrain)
            args = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(root)]
            assert main([*args, "--no-progress", "--jobs", "1"]) == 0
    store = Store.open(root)
    segment_stored(store, WindowSpec(length_s=7.5, stride_s=7.5))
    names = {r["name"] for r in store.logs_table().to_pylist()}
    by_log = {next(n for n in names if n.endswith(k)): v for k, v in truths.items()}
    rows = [
        r
        for r in store.segments_table().to_pylist()
        if r["kind"] == "window" and '"length_s":7.5' in r["params"].replace(" ", "")
    ]
    append_events(store, truth_label_events(store, rows, by_log), description="bench: truth")
    spec = DatasetSpec(
        kind="window",
        filters=("param.length_s == 7.5",),
        channels=("taxels", "joints", "imu"),
        folds=3,
        targets="step",
    )
    return store, create_dataset(store, "quad", spec).version.ref


def borealtc_store(work: Path, source: Path, folds: int) -> tuple[Any, str]:
    from terrainlog.datasets import DatasetSpec, create_dataset
    from terrainlog.segment.spec import WindowSpec
    from terrainlog.segment.stored import segment_stored
    from terrainlog.store import Store

    root = work / "borealtc-store"
    run_ingest([source], "husky-borealtc", root, jobs=2)
    store = Store.open(root)
    segment_stored(store, WindowSpec(length_s=10.0, stride_s=10.0))
    spec = DatasetSpec(
        kind="window",
        filters=("param.length_s == 10",),
        channels=("wheels",),
        folds=folds,
        targets="step",
    )
    return store, create_dataset(store, "steps", spec).version.ref


def _params(preset: Preset, generations: int = 0) -> dict[str, dict[str, str]]:
    """Every pipeline's parameters; `generations` > 0: CMA-ES on 2 inner folds."""
    out: dict[str, dict[str, str]] = {"minirocket": {"n_kernels": "840"}}
    for name in PUPPY:
        params = {} if name in ("puppy-lr", "puppy-sfa2") else {"n_nodes": str(preset.nodes)}
        if generations:
            params |= {"cma_generations": str(generations), "inner_folds": "2"}
            params |= {"n_jobs": "2"}
        out[name] = params
    return out


def _table(
    store: Any, ref: str, pipelines: tuple[str, ...], groups: dict[str, str], **kw: Any
) -> Any:
    from terrainlog.jobs.ablation import SensorGroup, run_ablation

    chosen = [SensorGroup(n, tuple(p.split(","))) for n, p in groups.items()]
    started = time.perf_counter()
    table = run_ablation(store, ref, pipelines, chosen, allow_untestable=True, **kw)
    print(f"  ({time.perf_counter() - started:.0f} s)")
    return table


def _comparison(
    store: Any,
    ref: str,
    groups: dict[str, str],
    preset: Preset,
    generations: int,
    *,
    plain_done: Any = None,
    cma_only: bool = False,
    cma_pipelines: tuple[str, ...] = (
        "puppy-elm",
        "puppy-rc",
        "puppy-lr",
        "puppy-sfa2",
        "puppy-rc-sfa",
    ),
) -> list[list[Any]]:
    """Table 1's rows; `plain_done(rows)` gets the rows without CMA-ES as soon as they are
    measured."""
    if cma_only:  # one pipeline at a time, each row handed on as soon as it is measured
        rows: list[list[Any]] = []
        for name in cma_pipelines:
            tuned = _table(store, ref, (name,), groups, params=_params(preset, generations))
            rows += _rows(tuned, tuned, groups, generations, only_tuned=True)
            if plain_done:
                plain_done(rows)
        return rows
    plain = _table(store, ref, (*PUPPY, "minirocket"), groups, params=_params(preset))
    if plain_done and generations:
        plain_done(_rows(plain, plain, groups, generations))
    tuned = plain
    if generations:
        tuned = _table(store, ref, PUPPY, groups, params=_params(preset, generations))
    return _rows(plain, tuned, groups, generations)


def _rows(
    plain: Any, tuned: Any, groups: dict[str, str], generations: int, *, only_tuned: bool = False
) -> list[list[Any]]:
    """Table 1's rows: each pipeline without CMA-ES (from `plain`), then with it (from
    `tuned`, when that is another table or `only_tuned`)."""
    tag = f" + CMA-ES ({generations} generations)"
    if only_tuned:
        tables = [(tag, tuned)]
    else:
        tables = [("", plain)] + ([(tag, tuned)] if tuned is not plain else [])
    rows = []
    for group in groups:
        for name in (*PUPPY, "minirocket"):
            for suffix, table in tables:
                if name in table.pipelines:
                    c = table.cell(group, name)
                    rows.append(
                        [
                            group,
                            name + suffix,
                            f"{100 * c.test_step_accuracy:.2f}",
                            f"{100 * c.test_segment_accuracy:.2f}",
                            f"{100 * c.train_step_accuracy:.2f}",
                            f"{c.fit_seconds:.1f}",
                        ]
                    )
    return rows


def _rc_against_elm(
    store: Any, ref: str, ablation: Any, preset: Preset, report: Report
) -> list[list[str]]:
    """Table 3: RC minus ELM on touch and minimal, with defaults and tuned by CMA-ES."""
    few = {g: GROUPS[g] for g in ("touch", "minimal")}
    params = _params(preset, preset.generations)
    tuned = _table(store, ref, ("puppy-elm", "puppy-rc"), few, params=params)
    finding, gaps = [], {}
    for label, table in (("defaults", ablation), ("CMA-ES", tuned)):
        for group in few:
            rc = table.cell(group, "puppy-rc").test_step_accuracy
            elm = table.cell(group, "puppy-elm").test_step_accuracy
            gaps[group, label] = 100 * (rc - elm)
            finding.append(
                [group, label, f"{100 * rc:.2f}", f"{100 * elm:.2f}", f"{100 * (rc - elm):+.2f}"]
            )
    report.table(
        "3. RC against ELM, SYNTHETIC quadruped, held-out step accuracy",
        ["group", "parameters", "RC %", "ELM %", "RC - ELM (points)"],
        finding,
        note=rc_verdict(gaps),
    )
    print(rc_verdict(gaps))
    return finding


def rc_verdict(gaps: dict[tuple[str, str], float]) -> str:
    """The seed's few-channels finding in words, as measured: RC about 10 points ahead of
    ELM on the four touch signals, both about level on the minimal group."""
    words = []
    for label in ("defaults", "CMA-ES"):
        touch, minimal = gaps["touch", label], gaps["minimal", label]
        way = "ahead of" if touch > 0 else "behind"
        holds = "holds" if touch > 0 and touch > minimal else "does not hold"
        words.append(
            f"with {label}, RC is {abs(touch):.1f} points {way} ELM on touch and "
            f"{minimal:+.1f} on minimal: the finding {holds}"
        )
    return (
        "The seed's finding (RC about 10 points ahead of ELM with only the touch sensors, "
        "level with more channels), measured: " + "; ".join(words) + "."
    )


def _fold_steps(dataset: Any, pipeline: str, params: dict[str, str]) -> tuple[float, float]:
    """(held-out step accuracy, held-out run accuracy) of `pipeline` on whole runs."""
    from terrainlog.jobs.train import _fit, _settings
    from terrainlog.models.registry import make_pipeline

    right = total = runs_right = 0
    for fold in sorted(set(dataset.folds.tolist())):
        train, test = dataset.folds != fold, dataset.folds == fold
        settings = _settings(pipeline, params, 0, dataset, lambda _t: None)
        model = make_pipeline(pipeline, dataset.channel_names, **settings)
        X, y, steps = dataset.X, dataset.y, dataset.step_y
        _fit(model, X[train], y[train], dataset.groups[train], steps[train])
        predicted = np.asarray(model.predict_steps(X[test]), np.int64)
        labelled = steps[test] >= 0
        right += int((predicted[labelled] == steps[test][labelled]).sum())
        total += int(labelled.sum())
        runs_right += int((np.asarray(model.predict(X[test]), np.int64) == y[test]).sum())
    return right / max(total, 1), runs_right / len(dataset.y)


def _whole_runs(store: Any, ref: str, rows: str, preset: Preset) -> list[list[Any]]:
    """Table 4: the five pipelines, defaults, on the version's runs as whole sequences."""
    from terrainlog.datasets import load_dataset
    from terrainlog.datasets.steps import run_sequences
    from terrainlog.jobs.ablation import SensorGroup, group_rows

    data = load_dataset(store, ref)
    picked = group_rows(data.channel_names, SensorGroup("rows", tuple(rows.split(","))))
    runs = run_sequences(data)
    runs = dataclasses.replace(
        runs, X=runs.X[:, picked], channel_names=tuple(runs.channel_names[i] for i in picked)
    )
    lengths = runs.segments.column("samples").to_numpy()
    out = []
    for name in PUPPY:
        started = time.perf_counter()
        steps, whole = _fold_steps(runs, name, _params(preset)[name])
        out.append(
            [
                name,
                f"{100 * steps:.2f}",
                f"{100 * whole:.2f}",
                f"{len(runs)} ({lengths.min()} to {lengths.max()} steps)",
                f"{time.perf_counter() - started:.0f}",
            ]
        )
    return out


HEAD = ["group", "pipeline", "test steps %", "test segments %", "train steps %", "fit s"]
RUNS_HEAD = ["pipeline", "test steps %", "test runs %", "runs", "s"]


def _borealtc(
    work: Path,
    source: Path,
    preset: Preset,
    report: Report,
    *,
    cma_only: bool = False,
    cma_pipelines: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Tables 1b and 4b: BorealTC's wheels, 10 s windows and whole runs."""
    started = time.perf_counter()
    store, ref = borealtc_store(work, source, preset.borealtc_folds)
    print(f"BorealTC store and {ref} in {time.perf_counter() - started:.0f} s")
    folds = preset.borealtc_folds
    title = f"1b. BorealTC wheels, {ref}, 10 s windows, run-wise {folds} folds"

    def plain_done(rows: list[list[Any]]) -> None:
        report.table(title + " (CMA-ES rows still running)", HEAD, rows, key="1b")

    runs: list[list[Any]] = []
    if cma_only and cma_pipelines is None:  # the whole runs first: cheaper than the searches
        runs = _whole_runs(store, ref, "wheels/*", preset)
        report.table(f"4b. BorealTC wheels, whole runs of {ref}, defaults", RUNS_HEAD, runs)
    generations = preset.borealtc_generations
    rows = _comparison(
        store,
        ref,
        {"wheels": "wheels/*"},
        preset,
        generations,
        plain_done=plain_done,
        cma_only=cma_only,
        **({"cma_pipelines": cma_pipelines} if cma_pipelines else {}),
    )
    report.table(title + (" (CMA-ES rows only)" if cma_only else ""), HEAD, rows, key="1b")
    if cma_only:
        return {"borealtc": rows, "borealtc_runs": runs}
    try:  # a failure here must not cost the simulator's tables
        runs = _whole_runs(store, ref, "wheels/*", preset)
    except Exception as exc:
        report.text("4b", f"## 4b. BorealTC whole runs failed: {exc!r}\n")
        return {"borealtc": rows}
    report.table(f"4b. BorealTC wheels, whole runs of {ref}, defaults", RUNS_HEAD, runs)
    return {"borealtc": rows, "borealtc_runs": runs}


def _simulated(work: Path, preset: Preset, report: Report) -> dict[str, Any]:
    """Tables 1 to 4 on the SYNTHETIC quadruped."""
    out: dict[str, Any] = {}
    started = time.perf_counter()
    store, ref = simulated_store(work, preset)
    print(f"simulated store and dataset {ref} in {time.perf_counter() - started:.0f} s")
    rows = _comparison(store, ref, {"minimal": GROUPS["minimal"]}, preset, preset.generations)
    report.table(f"1. SYNTHETIC quadruped, {ref}, 7.5 s windows, run-wise 3 folds", HEAD, rows)
    out["simulated"] = rows
    ablation = _table(
        store, ref, (*SUPERVISED, "puppy-rc-sfa", "puppy-sfa2"), GROUPS, params=_params(preset)
    )
    print("2. sensor groups (the seed's tables III and V)\n" + ablation.text())
    report.text(
        "ablation",
        "## 2. Sensor groups, SYNTHETIC quadruped (the seed's tables III and V)\n\n```\n"
        + ablation.text()
        + "\n```\n",
    )
    out["ablation"] = ablation.as_json()
    out["rc_vs_elm"] = _rc_against_elm(store, ref, ablation, preset, report)
    rows = _whole_runs(store, ref, GROUPS["minimal"], preset)
    report.table(f"4. SYNTHETIC quadruped, whole runs of {ref}, minimal, defaults", RUNS_HEAD, rows)
    out["simulated_runs"] = rows
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick")
    parser.add_argument("--full", action="store_true", help="the same as --preset full")
    parser.add_argument("--no-borealtc", action="store_true")
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC)
    parser.add_argument("--results", type=Path, default=RESULTS, help="the markdown file")
    parser.add_argument("--no-simulated", action="store_true", help="BorealTC only")
    parser.add_argument(
        "--cma-only", action="store_true", help="BorealTC's CMA-ES rows only (table 1b)"
    )
    parser.add_argument(
        "--cma-pipelines",
        help="with --cma-only: these pipelines only (comma-separated), no whole-runs table",
    )
    args = parser.parse_args()
    cma_pipelines = tuple(args.cma_pipelines.split(",")) if args.cma_pipelines else None
    name = "full" if args.full else args.preset
    preset = PRESETS[name]
    report = Report(args.results, name, preset)
    _register()
    result: dict[str, Any] = {"machine": machine(), "preset": preset.__dict__, "tables": {}}
    with tempfile.TemporaryDirectory(prefix="puppy-bench-") as tmp:
        work = Path(tmp)
        if not args.no_borealtc and args.borealtc.exists():  # first: the longest searches
            tables = _borealtc(
                work,
                args.borealtc,
                preset,
                report,
                cma_only=args.cma_only,
                cma_pipelines=cma_pipelines,
            )
            result["tables"] |= tables
        if not (args.no_simulated or args.cma_only):
            result["tables"] |= _simulated(work, preset, report)
    print(f"results: {write_json('puppy_pipelines', result)} and {report.path}")


if __name__ == "__main__":
    main()
