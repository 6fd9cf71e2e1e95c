"""`terrainlog evaluate` and `terrainlog report`: re-score runs from their stored out-of-fold
predictions, compare them, and write HTML and markdown reports."""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from terrainlog.errors import TerrainlogError
from terrainlog.evaluation import Metrics, score
from terrainlog.store import Store, hash_file

__all__ = ["StoredRun", "compare", "load_runs", "write_report"]


@dataclass
class StoredRun:
    row: dict[str, Any]
    metrics: Metrics  # re-scored from the stored predictions
    folds: list[Metrics]

    @property
    def run_id(self) -> str:
        return str(self.row["run_id"])


def load_runs(store: Store, run_ids: list[str]) -> list[StoredRun]:
    """The named runs (id prefixes), re-scored from their predictions objects."""
    rows = store.runs.read().to_pylist() if store.runs.exists() else []
    out = []
    for wanted in run_ids:
        hits = [r for r in rows if r["run_id"].startswith(wanted)]
        if len(hits) != 1:
            known = ", ".join(r["run_id"] for r in rows) or "none"
            raise TerrainlogError(f"{store.root}: {len(hits)} runs match {wanted!r}; runs: {known}")
        out.append(_rescore(store, hits[0]))
    return out


def _rescore(store: Store, row: dict[str, Any]) -> StoredRun:
    path = store.objects.path_of(row["predictions_sha256"])
    if not path.is_file() or hash_file(path)[0] != row["predictions_sha256"]:
        raise TerrainlogError(
            f"run {row['run_id']}: its predictions object is missing or "
            "damaged; run `terrainlog store verify`"
        )
    table = pq.read_table(path).to_pandas()
    classes = tuple(row["classes"])
    pooled = score(table["true"], table["predicted"], classes)
    folds = [score(g["true"], g["predicted"], classes) for _, g in table.groupby("fold")]
    recorded = Metrics.from_json(json.loads(row["metrics"]))
    if abs(recorded.accuracy - pooled.accuracy) > 1e-12:
        raise TerrainlogError(
            f"run {row['run_id']}: re-scored accuracy {pooled.accuracy:.4f} "
            f"differs from the recorded {recorded.accuracy:.4f}"
        )
    return StoredRun(row, pooled, folds)


def compare(runs: list[StoredRun]) -> str:
    """A side-by-side table of runs; refuses runs on different dataset versions."""
    datasets = {(r.row["dataset"], r.row["dataset_sha256"]) for r in runs}
    if len(datasets) > 1:
        raise TerrainlogError(
            "runs on different dataset versions cannot be compared: "
            + ", ".join(f"{r.run_id} on {r.row['dataset']}" for r in runs)
        )
    lines = [
        f"dataset {runs[0].row['dataset']} ({runs[0].row['split']})",
        "run           pipeline               accuracy  macro-F1  fold acc (mean ± sd)  fit s",
    ]
    for r in runs:
        accs = [f.accuracy for f in r.folds]
        lines.append(
            f"{r.run_id:13} {r.row['pipeline']:22} {r.metrics.accuracy:8.3f}  "
            f"{r.metrics.macro_f1:8.3f}  {np.mean(accs):.3f} ± {np.std(accs):.3f}"
            f"         {r.row['fit_seconds']:.1f}"
        )
    return "\n".join(lines)


def _confusion_svg(m: Metrics, cell: int = 44) -> str:
    """The confusion matrix as an SVG heat map (rows: true class, columns: predicted)."""
    k = len(m.classes)
    pad = 110
    size = pad + cell * k + 10
    peak = max(max(row) for row in m.confusion) or 1
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" '
        'font-family="sans-serif" font-size="11">'
    ]
    for i, row in enumerate(m.confusion):
        for j, value in enumerate(row):
            shade = int(255 - 200 * value / peak)
            x, y = pad + j * cell, pad + i * cell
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
            f'<text x="{pad - 4}" y="{pad + i * cell + cell / 2 + 4}" '
            f'text-anchor="end">{name}</text>'
        )
        parts.append(
            f'<text transform="translate({pad + i * cell + cell / 2},{pad - 4}) '
            f'rotate(-45)">{name}</text>'
        )
    parts.append('<text x="4" y="14">true ↓ / predicted →</text></svg>')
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
    """The pipeline's own figures: a feature-selection curve, feature importances."""
    from terrainlog.models.persist import load_model

    try:
        model = load_model(store.objects.path_of(run.row["model_sha256"]), run.row["model_sha256"])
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
    return "".join(html_parts), md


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
        body.append(
            f"<h2>{html.escape(title)}</h2><p>split: {html.escape(r.row['split'])}; params: "
            f"{params}; seed {r.row['seed']}; accuracy {r.metrics.accuracy:.3f}, macro-F1 "
            f"{r.metrics.macro_f1:.3f} (pooled over out-of-fold predictions)</p>"
            f"<table border=1 cellpadding=3>{cells}</table>{_confusion_svg(r.metrics)}{plots}"
        )
        md += [
            "",
            f"## {title}",
            "",
            f"split: {r.row['split']}; params: {r.row['params']}",
            f"accuracy {r.metrics.accuracy:.3f}, macro-F1 {r.metrics.macro_f1:.3f}",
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
