"""`terrainlog evaluate` and `terrainlog report`: re-score runs from their stored out-of-fold
predictions, compare them, and write HTML and markdown reports.

Runs compare when their dataset versions hold the same segments, with the same labels, in the
same folds: the same version, or versions that differ only in how segments become arrays
(other channels of the same windows, another dtype). Anything else is refused, naming what
differs. Segments a run did not score (invalid samples, untestable classes) are named.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from terrainlog.engine.base import describe_engine
from terrainlog.errors import TerrainlogError
from terrainlog.evaluation import Metrics, expected_calibration_error, score
from terrainlog.store import Store, hash_file

__all__ = [
    "SPLIT_COLUMNS",
    "StoredRun",
    "check_comparable",
    "compare",
    "confusion_svg",
    "load_runs",
    "text_width",
    "write_report",
]

SPLIT_COLUMNS = ("segment_id", "label", "fold")  # what must agree for runs to compare


@dataclass
class StoredRun:
    row: dict[str, Any]
    metrics: Metrics  # re-scored from the stored predictions
    folds: list[Metrics]
    scored: int = 0  # segments scored
    unscored: int = 0  # predicted but not scored (untestable classes)
    untestable: tuple[str, ...] = ()  # what was left unscored, in words
    left_out_invalid: int = 0  # segments with invalid samples, neither trained nor scored
    split: pd.DataFrame | None = None  # the version's segments, labels and folds (several)
    steps: Metrics | None = None  # per time step, re-scored (datasets with step targets)
    step_folds: list[Metrics] | None = None
    # the scored segments' out-of-fold confidences, calibrated ones (--calibrate) and
    # whether each prediction was right; the smoothed predictions re-scored (--smooth)
    confidence: np.ndarray | None = None
    calibrated: np.ndarray | None = None
    correct: np.ndarray | None = None
    smoothed: Metrics | None = None

    @property
    def ece(self) -> float | None:
        """Expected calibration error of the out-of-fold confidences (None: no segments)."""
        if self.confidence is None or self.correct is None or not len(self.confidence):
            return None
        return expected_calibration_error(self.confidence, self.correct)

    @property
    def ece_calibrated(self) -> float | None:
        if self.calibrated is None or self.correct is None or not len(self.calibrated):
            return None
        return expected_calibration_error(self.calibrated, self.correct)

    @property
    def recorded(self) -> dict[str, Any]:
        """The run's metrics JSON."""
        out: dict[str, Any] = json.loads(self.row["metrics"])
        return out

    @property
    def run_id(self) -> str:
        return str(self.row["run_id"])

    @property
    def dataset(self) -> str:
        return str(self.row["dataset"])

    @property
    def engine(self) -> str:
        """Where the run's folds ran, in words ("ray at HOST:PORT, 16 workers"; "-" for a
        run recorded before engines were)."""
        from terrainlog.jobs.train import run_engine

        return describe_engine(run_engine(self.row))

    @property
    def fit_cpu_seconds(self) -> float | None:
        """The CPU seconds of the run's fold fits (None: recorded before CPU time was)."""
        from terrainlog.jobs.train import run_cpu_seconds

        return run_cpu_seconds(self.row)

    @property
    def fit_text(self) -> str:
        """The fit's wall and CPU seconds in words ("CPU not recorded" for older runs)."""
        cpu = self.fit_cpu_seconds
        shown = "CPU not recorded" if cpu is None else f"CPU {cpu:.1f} s"
        return f"{float(self.row['fit_seconds']):.1f} s wall, {shown}"


def load_runs(store: Store, run_ids: list[str]) -> list[StoredRun]:
    """The named runs (id prefixes), re-scored from their predictions objects; runs on
    several dataset versions are checked to hold the same segments in the same folds."""
    rows = store.runs.read().to_pylist() if store.runs.exists() else []
    out = []
    for wanted in run_ids:
        hits = [r for r in rows if r["run_id"].startswith(wanted)]
        if len(hits) != 1:
            known = ", ".join(r["run_id"] for r in rows) or "none"
            raise TerrainlogError(f"{store.root}: {len(hits)} runs match {wanted!r}; runs: {known}")
        out.append(_rescore(store, hits[0]))
    if len({(r.dataset, r.row["dataset_sha256"]) for r in out}) > 1:
        splits: dict[str, pd.DataFrame] = {}
        for run in out:
            if run.dataset not in splits:
                splits[run.dataset] = _split_of(store, run.dataset)
            run.split = splits[run.dataset]
        check_comparable(out)
    return out


def _split_of(store: Store, ref: str) -> pd.DataFrame:
    from terrainlog.datasets import load_index

    _info, index = load_index(store, ref)
    frame = index.frame[list(SPLIT_COLUMNS)].astype({"fold": "int64"})
    return frame.sort_values("segment_id").reset_index(drop=True)


def _split_difference(first: pd.DataFrame, other: pd.DataFrame) -> str | None:
    """What differs between two versions' (segment, label, fold) tables, or None."""
    a, b = set(first["segment_id"]), set(other["segment_id"])
    if a != b:
        return (
            f"different segments ({len(a - b)} only in the first, {len(b - a)} only in the "
            f"second, {len(a & b)} in both)"
        )
    joined = first.merge(other, on="segment_id", suffixes=("_a", "_b"))
    relabelled = int((joined["label_a"] != joined["label_b"]).sum())
    if relabelled:
        return f"the same segments with other labels ({relabelled} segments differ)"
    moved = int((joined["fold_a"] != joined["fold_b"]).sum())
    if moved:
        return f"the same segments in other folds ({moved} segments in another fold)"
    return None


def check_comparable(runs: list[StoredRun]) -> None:
    """Refuse runs whose dataset versions differ in segments, labels or folds (each run's
    `split` must be filled when the versions differ)."""
    first = runs[0]
    for run in runs[1:]:
        if (run.dataset, run.row["dataset_sha256"]) == (first.dataset, first.row["dataset_sha256"]):
            continue
        if first.split is None or run.split is None:
            raise TerrainlogError(
                f"runs {first.run_id} on {first.dataset} and {run.run_id} on {run.dataset}: "
                "load them with load_runs to compare runs on different dataset versions"
            )
        problem = _split_difference(first.split, run.split)
        if problem:
            raise TerrainlogError(
                f"runs {first.run_id} on {first.dataset} and {run.run_id} on {run.dataset} "
                f"cannot be compared: the versions hold {problem}; runs compare on versions "
                "with the same segments, labels and folds"
            )


def _rescore(store: Store, row: dict[str, Any]) -> StoredRun:
    path = store.object_path(row["predictions_sha256"], f"the predictions of run {row['run_id']}")
    if not path.is_file() or hash_file(path)[0] != row["predictions_sha256"]:
        raise TerrainlogError(
            f"run {row['run_id']}: its predictions object is missing or "
            "damaged; run `terrainlog store verify`"
        )
    everything = pq.read_table(path).to_pandas()
    scored = everything["scored"].astype(bool) if "scored" in everything.columns else None
    table = everything if scored is None else everything[scored]
    classes = tuple(row["classes"])
    pooled = score(table["true"], table["predicted"], classes)
    folds = [score(g["true"], g["predicted"], classes) for _, g in table.groupby("fold")]
    raw = json.loads(row["metrics"])
    recorded = Metrics.from_json(raw)
    if abs(recorded.accuracy - pooled.accuracy) > 1e-12:
        raise TerrainlogError(
            f"run {row['run_id']}: re-scored accuracy {pooled.accuracy:.4f} "
            f"differs from the recorded {recorded.accuracy:.4f}"
        )
    untestable = tuple(_untestable_text(u) for u in raw.get("untestable", []))
    smoothed = None
    if "smoothed" in table.columns:
        smoothed = score(table["true"], table["smoothed"], classes)
        kept = raw.get("smoothing", {}).get("accuracy")
        if kept is not None and abs(kept - smoothed.accuracy) > 1e-12:
            raise TerrainlogError(
                f"run {row['run_id']}: re-scored smoothed accuracy {smoothed.accuracy:.4f} "
                f"differs from the recorded {kept:.4f}"
            )
    steps, step_folds = _rescore_steps(table, classes)
    recorded_steps = Metrics.from_json(raw["steps"]) if "steps" in raw else None
    if steps and recorded_steps and abs(recorded_steps.accuracy - steps.accuracy) > 1e-12:
        raise TerrainlogError(
            f"run {row['run_id']}: re-scored step accuracy {steps.accuracy:.4f} differs "
            f"from the recorded {recorded_steps.accuracy:.4f}"
        )
    return StoredRun(
        row,
        pooled,
        folds,
        scored=len(table),
        unscored=len(everything) - len(table),
        untestable=untestable,
        left_out_invalid=int(raw.get("left_out_invalid", 0)),
        steps=steps,
        step_folds=step_folds,
        confidence=np.clip(table["confidence"].to_numpy(dtype=np.float64), 0.0, 1.0),
        calibrated=(
            table["calibrated"].to_numpy(dtype=np.float64)
            if "calibrated" in table.columns
            else None
        ),
        correct=(table["true"].to_numpy() == table["predicted"].to_numpy()),
        smoothed=smoothed,
    )


def _rescore_steps(
    table: pd.DataFrame, classes: tuple[str, ...]
) -> tuple[Metrics | None, list[Metrics] | None]:
    """Pooled and per-fold metrics over the labelled time steps of the scored segments,
    where the predictions hold steps (datasets with step targets)."""
    if "steps_true" not in table.columns or table.empty:
        return None, None

    def of(part: pd.DataFrame) -> Metrics | None:
        true = np.concatenate([np.asarray(v, np.int64) for v in part["steps_true"]])
        predicted = np.concatenate([np.asarray(v, np.int64) for v in part["steps_predicted"]])
        labelled = true >= 0
        return score(true[labelled], predicted[labelled], classes) if labelled.any() else None

    folds = [m for _, g in table.groupby("fold") if (m := of(g)) is not None]
    return of(table), folds


def _untestable_text(entry: dict[str, Any]) -> str:
    names = ", ".join(entry.get("names") or entry.get("groups") or [])
    return f"fold {entry['fold']}: class {entry['label']} ({entry['segments']} segments of {names})"


def compare(runs: list[StoredRun]) -> str:
    """A side-by-side table of runs; refuses runs whose dataset versions differ in segments,
    labels or folds (see `check_comparable`)."""
    check_comparable(runs)
    versions = list(dict.fromkeys(r.dataset for r in runs))
    head = (
        f"dataset {versions[0]}"
        if len(versions) == 1
        else f"datasets {', '.join(versions)} (the same segments, labels and folds)"
    )
    lines = [
        f"{head} ({runs[0].row['split'].split('; untestable')[0]})",
        "run           pipeline               accuracy  macro-F1  fold acc (mean ± sd)"
        "    fit s    cpu s",
    ]
    with_steps = any(r.steps is not None for r in runs)
    if with_steps:
        lines[1] += "  step acc"
    with_smoothed = any(r.smoothed is not None for r in runs)
    if with_smoothed:
        lines[1] += "  smoothed"
    with_calibrated = any(r.calibrated is not None for r in runs)
    if with_calibrated:
        lines[1] += "    ECE  calib."
    width = max(len(v) for v in versions) + 2
    if len(versions) > 1:  # which row is which version (and so which channels)
        lines[1] = f"{'dataset':{width}}{lines[1]}"
    for r in runs:
        accs = [f.accuracy for f in r.folds]
        line = (
            (f"{r.dataset:{width}}" if len(versions) > 1 else "")
            + f"{r.run_id:13} {r.row['pipeline']:22} {r.metrics.accuracy:8.3f}  "
            f"{r.metrics.macro_f1:8.3f}  {np.mean(accs):.3f} ± {np.std(accs):.3f}"
            f"       {r.row['fit_seconds']:9.1f}  {_seconds(r.fit_cpu_seconds):>7}"
        )
        if with_steps:
            line += f"  {r.steps.accuracy:8.3f}" if r.steps is not None else "         -"
        if with_smoothed:
            line += f"  {r.smoothed.accuracy:8.3f}" if r.smoothed is not None else "         -"
        if with_calibrated:
            line += f"  {_number(r.ece):>5}  {_number(r.ece_calibrated):>6}"
        lines.append(line)
    if with_steps:
        lines.append(
            "step acc: the share of labelled time steps classified right (per-step "
            "pipelines label every step; others give each step their segment's class)"
        )
    lines.append(
        "fit s / cpu s: the folds' fits in wall / CPU seconds (wall grows with load; -: not "
        "recorded)"
    )
    if with_smoothed:
        lines.append(
            "smoothed: accuracy of the HMM-smoothed predictions (train --smooth; the other "
            "columns score the segments judged alone)"
        )
    if with_calibrated:
        lines.append(
            "ECE / calib.: expected calibration error of the out-of-fold confidences, raw and "
            "calibrated on inner folds (train --calibrate; -: not calibrated)"
        )
    return "\n".join(lines + _notes(runs))


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _confidence_parts(run: StoredRun) -> tuple[str, list[str]]:
    """The run's reliability table and diagram, and its smoothing, where it has them."""
    from terrainlog.evaluation.confidence_report import calibration_section, smoothing_section

    body, md = "", list[str]()
    if run.confidence is not None and run.correct is not None and len(run.confidence):
        part, lines = calibration_section(
            run.confidence, run.calibrated, run.correct, run.recorded.get("calibration")
        )
        body, md = body + part, md + lines
    smoothing = run.recorded.get("smoothing")
    if isinstance(smoothing, dict):
        part, lines = smoothing_section(smoothing)
        body, md = body + part, md + lines
    return body, md


def _notes(runs: list[StoredRun]) -> list[str]:
    """What each run left unscored, and scored counts where runs differ."""
    notes = []
    if len({r.scored for r in runs}) > 1:
        counts = ", ".join(f"{r.run_id} {r.scored}" for r in runs)
        notes.append(
            f"note: the runs scored different numbers of segments ({counts}): segments with "
            "invalid samples in a run's channels, or of untestable classes, are left out"
        )
    for r in runs:
        if r.metrics.unaveraged:
            notes.append(f"{r.run_id}: macro-F1{r.metrics.macro_scope()}")
        for text in r.untestable:
            notes.append(f"{r.run_id}: untestable, not scored: {text}")
    return notes


FONT_PX = 11  # the confusion matrix's text size
CAPTION = "true ↓ / predicted →"
# Advance widths of sans-serif glyphs in em, generous (DejaVu Sans, the widest common
# sans-serif, and Liberation/Arial fit inside them): a label's estimated width is never less
# than the browser draws, so the margins made from it always hold it.
_NARROW, _WIDE = set("fijlrtI.,:;!|'()[] "), set("mwMW@%")


def text_width(text: str, size: float = FONT_PX) -> float:
    """A generous estimate of `text`'s width in pixels at font size `size`."""
    em = sum(
        0.42 if c in _NARROW else 1.0 if c in _WIDE else 0.8 if c.isupper() else 0.66 for c in text
    )
    return em * size


def confusion_svg(m: Metrics, cell: int = 44) -> str:
    """The confusion matrix as an SVG heat map (rows: true class, columns: predicted). The
    margins are sized from the longest class name: row names right-aligned on the left,
    column names rotated 45 degrees above, the last one's tail inside the right edge."""
    k = len(m.classes)
    longest = max((text_width(label) for label in m.classes), default=0.0)
    slant = longest * 0.7072 + FONT_PX  # a 45-degree name's height and width, and its glyphs
    left = int(max(longest, text_width(CAPTION)) + 12)
    top = int(max(slant, 2 * FONT_PX) + 24)  # the caption's line above the names
    width = int(max(left + cell * k + 10, left + cell * (k - 0.5) + slant + 6))
    height = top + cell * k + 10
    peak = max(max(row) for row in m.confusion) or 1
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'font-family="sans-serif" font-size="{FONT_PX}" class="confusion">'
    ]
    for i, row in enumerate(m.confusion):
        for j, value in enumerate(row):
            shade = int(255 - 200 * value / peak)
            x, y = left + j * cell, top + i * cell
            ink = "#fff" if value > peak / 2 else "#000"
            parts.append(
                f'<rect x="{x}" y="{y}" width="{cell}" height="{cell}" '
                f'fill="rgb({shade},{shade},255)" stroke="#888"/>'
                f'<text x="{x + cell / 2}" y="{y + cell / 2 + 4}" text-anchor="middle" '
                f'fill="{ink}">{value}</text>'
            )
    for i, label in enumerate(m.classes):
        name = html.escape(label)
        parts.append(
            f'<text x="{left - 4}" y="{top + i * cell + cell / 2 + 4}" '
            f'text-anchor="end">{name}</text>'
        )
        parts.append(
            f'<text transform="translate({left + i * cell + cell / 2},{top - 4}) '
            f'rotate(-45)">{name}</text>'
        )
    parts.append(f'<text x="4" y="{FONT_PX + 3}">{CAPTION}</text></svg>')
    return "".join(parts)


def _class_table(m: Metrics) -> list[list[str]]:
    rows = [["class", "support", "precision", "recall", "specificity", "F1"]]
    for c in m.per_class:
        rows.append(
            [
                c.label,
                str(c.support),
                f"{c.precision:.3f}",
                f"{c.recall:.3f}",
                f"{c.specificity:.3f}",
                f"{c.f1:.3f}",
            ]
        )
    return rows


def _model_plots(store: Store, run: StoredRun) -> tuple[str, list[str]]:
    """The pipeline's own figures: a feature-selection curve, feature importances, a learned
    pipeline's training curves, contrastive-attributes' GMM components."""
    from terrainlog.models.persist import load_model

    try:
        sha = run.row["model_sha256"]
        model = load_model(store.object_path(sha, f"the model of run {run.row['run_id']}"), sha)
    except Exception as exc:  # a report without the plots still reports the metrics
        return "", [f"model not loaded for its plots: {exc}"]
    html_parts, md = [], []
    curve = getattr(model, "selection_curve_", None)
    if curve:
        items = "".join(
            f"<tr><td>{html.escape(str(f))}</td><td>{s:.3f}</td><td>"
            f"{'added' if ok else '—'}</td></tr>"
            for f, s, ok in curve
        )
        html_parts.append(
            "<h3>Feature selection (mean macro-F1 of 3 fits)</h3><table><tr>"
            f"<th>feature</th><th>F1</th><th></th></tr>{items}</table>"
        )
        md += ["", "Feature selection:", ""] + [
            f"- {f}: {s:.3f}{' (added)' if ok else ''}" for f, s, ok in curve
        ]
    importances = getattr(model, "feature_importances_", None)
    names = getattr(model, "feature_names_", None)
    if importances is not None and names is not None:
        top = sorted(zip(names, importances, strict=False), key=lambda p: -p[1])[:15]
        peak = max(v for _, v in top) or 1.0
        bars = "".join(
            f'<tr><td>{html.escape(str(n))}</td><td><div style="background:#66c;'
            f'width:{int(300 * v / peak)}px">&nbsp;</div></td><td>{v:.3f}</td></tr>'
            for n, v in top
        )
        html_parts.append(f"<h3>Feature importances</h3><table>{bars}</table>")
        md += ["", "Feature importances:", ""] + [f"- {n}: {v:.3f}" for n, v in top]
    for figure in (_curves_figure, _attributes_figure):
        try:
            figure_html, figure_md = figure(store, run, model)
        except (TerrainlogError, ValueError) as exc:  # the metrics are reported all the same
            figure_html, figure_md = "", [f"figure {figure.__name__[1:]} not drawn: {exc}"]
        html_parts.append(figure_html)
        md += figure_md
    return "".join(html_parts), md


def _curves_figure(_store: Store, _run: StoredRun, model: Any) -> tuple[str, list[str]]:
    """A learned pipeline's training curves (loss and accuracy per epoch, the epoch kept) and
    where each network's training stopped; nothing for other pipelines."""
    curves = getattr(model, "curves_", None)
    if not curves or not any(c.get("train_loss") for c in curves):
        return "", []
    from terrainlog.models.learned_plots import curves_svg, stopping_text

    lines = [f"network {i + 1}: {stopping_text(c)}" for i, c in enumerate(curves)]
    items = "".join(f"<li>{html.escape(line)}</li>" for line in lines)
    figure = f"<h3>Training curves</h3>{curves_svg(curves)}<ul>{items}</ul>"
    return figure, ["", "Training curves (the HTML report draws them):", ""] + [
        f"- {line}" for line in lines
    ]


ATTRIBUTE_POINTS = 1500  # segments drawn at most in the attributes figure


def _attributes_figure(store: Store, run: StoredRun, model: Any) -> tuple[str, list[str]]:
    """contrastive-attributes: the dataset's segments in the reduced space with the GMM's
    components as one-sigma ellipses (at most ATTRIBUTE_POINTS segments, drawn at random);
    nothing for other pipelines."""
    if not hasattr(model, "gmm_means_") or not hasattr(model, "embed"):
        return "", []
    from terrainlog.datasets import load_dataset
    from terrainlog.models.learned_plots import attributes_svg

    dataset = load_dataset(store, run.dataset)
    whole = np.flatnonzero(dataset.valid.all(axis=1))
    if len(whole) > ATTRIBUTE_POINTS:
        whole = np.sort(np.random.default_rng(0).choice(whole, ATTRIBUTE_POINTS, replace=False))
    labels = np.asarray(dataset.classes)[dataset.y[whole]]
    svg = attributes_svg(model, dataset.X[whole], labels)
    names = ", ".join(model.attribute_names_[:2])
    text = (
        f"{len(whole)} segments of {run.dataset} (the final model's training data) in the "
        f"first two reduced dimensions ({names}), coloured by label; black: the GMM's "
        f"{len(model.gmm_means_)} components, one-sigma ellipses and their means"
    )
    means = [
        "- component {}: {} (weight {:.3f})".format(
            k + 1, ", ".join(f"{v:.3f}" for v in mean), float(weight)
        )
        for k, (mean, weight) in enumerate(zip(model.gmm_means_, model.gmm_weights_, strict=True))
    ]
    figure = f"<h3>Terrain attributes (GMM)</h3>{svg}<p>{html.escape(text)}</p>"
    return figure, ["", "Terrain attributes (GMM component means):", "", *means]


def _selection_part(run: StoredRun) -> tuple[str, list[str]]:
    """The channel groups a run trained with --select-channels chose (none otherwise)."""
    from terrainlog.models.channel_select import selection_section

    return selection_section(run.recorded.get("channel_selection"))


def _left_out(run: StoredRun) -> list[str]:
    out = [f"untestable, not scored: {t}" for t in run.untestable]
    if run.left_out_invalid:
        out.append(
            f"{run.left_out_invalid} segments with invalid samples, neither trained on nor scored"
        )
    return out


def write_report(store: Store, runs: list[StoredRun], out: Path) -> tuple[Path, Path]:
    """report.html (with SVG confusion matrices) and report.md in folder `out`."""
    out.mkdir(parents=True, exist_ok=True)
    body = [f"<h1>terrainlog report</h1><pre>{html.escape(compare(runs))}</pre>"]
    md = ["# terrainlog report", "", "```", compare(runs), "```"]
    for r in runs:
        title = f"Run {r.run_id}: {r.row['pipeline']} on {r.row['dataset']}"
        params = html.escape(r.row["params"])
        table = _class_table(r.metrics)
        cells = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in table
        )
        plots, plot_md = _model_plots(store, r)
        confidence_html, confidence_md = _confidence_parts(r)
        plots, plot_md = confidence_html + plots, confidence_md + plot_md
        selection_html, selection_md = _selection_part(r)
        plots, plot_md = selection_html + plots, selection_md + plot_md
        left_out = _left_out(r)
        left_out_html = "".join(f"<p><b>Left out:</b> {html.escape(t)}</p>" for t in left_out)
        body.append(
            f"<h2>{html.escape(title)}</h2><p>split: {html.escape(r.row['split'])}; params: "
            f"{params}; seed {r.row['seed']}; engine {html.escape(r.engine)}; fit "
            f"{html.escape(r.fit_text)}; accuracy {r.metrics.accuracy:.3f}, macro-F1 "
            f"{r.metrics.macro_f1:.3f}{html.escape(r.metrics.macro_scope())} (pooled over "
            f"out-of-fold predictions of {r.scored} segments)</p>{left_out_html}"
            f"<table border=1 cellpadding=3>{cells}</table>{confusion_svg(r.metrics)}{plots}"
        )
        md += [
            "",
            f"## {title}",
            "",
            f"split: {r.row['split']}; params: {r.row['params']}; engine: {r.engine}; "
            f"fit {r.fit_text}",
            f"accuracy {r.metrics.accuracy:.3f}, macro-F1 {r.metrics.macro_f1:.3f}"
            f"{r.metrics.macro_scope()} ({r.scored} segments scored)",
            *[f"Left out: {t}" for t in left_out],
            "",
            "| " + " | ".join(table[0]) + " |",
            "|" + "---|" * len(table[0]),
        ]
        md += ["| " + " | ".join(row) + " |" for row in table[1:]] + plot_md
    html_path, md_path = out / "report.html", out / "report.md"
    html_path.write_text(
        "<!doctype html><meta charset=utf-8><title>terrainlog report</title>"
        "<style>body{font-family:sans-serif;max-width:960px;margin:2em auto}"
        "td,th{padding:2px 8px}</style>" + "".join(body)
    )
    md_path.write_text("\n".join(md) + "\n")
    return html_path, md_path
