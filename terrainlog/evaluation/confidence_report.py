"""The report's sections on confidences and smoothing: a reliability table (text), a
reliability diagram (SVG, beside the report's other figures), and the smoothing's scores
and switch delays."""

from __future__ import annotations

import html
from typing import Any

import numpy as np
import numpy.typing as npt

from terrainlog.evaluation.calibration import (
    BINS,
    ReliabilityBin,
    expected_calibration_error,
    reliability,
)

__all__ = ["calibration_section", "reliability_svg", "reliability_text", "smoothing_section"]

SWITCH_ROWS = 40  # switch delays listed in a report at most


def _cell(value: float) -> str:
    return "-" if np.isnan(value) else f"{value:.3f}"


def reliability_text(tables: dict[str, list[ReliabilityBin]]) -> list[str]:
    """The reliability table: per bin, its segments, mean confidence and accuracy, one
    column group per named table (raw, calibrated)."""
    names = list(tables)
    head = "bin          " + "".join(f"| {n:>10} n   conf   acc  " for n in names)
    lines = [head]
    first = tables[names[0]]
    for b, row in enumerate(first):
        line = f"{row.low:.1f}-{row.high:.1f}      "
        for name in names:
            cell = tables[name][b]
            line += f"| {cell.count:>12} {_cell(cell.confidence):>6} {_cell(cell.accuracy):>5} "
        lines.append(line)
    return lines


def reliability_svg(tables: dict[str, list[ReliabilityBin]], size: int = 260) -> str:
    """A reliability diagram: accuracy against mean confidence per bin (one series per
    table, dot area by segments), the diagonal a calibrated pipeline would lie on."""
    pad = 36
    colours = ["#c33", "#36c", "#393"]
    scale = size - 2 * pad

    def xy(c: float, a: float) -> tuple[float, float]:
        return pad + c * scale, size - pad - a * scale

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size + 120}" height="{size}" '
        'font-family="sans-serif" font-size="11" class="reliability">',
        f'<rect x="{pad}" y="{pad}" width="{scale}" height="{scale}" fill="none" stroke="#888"/>',
        f'<line x1="{pad}" y1="{size - pad}" x2="{size - pad}" y2="{pad}" stroke="#aaa" '
        'stroke-dasharray="4 3"/>',
        f'<text x="{size / 2}" y="{size - 8}" text-anchor="middle">confidence</text>',
        f'<text transform="translate(12,{size / 2}) rotate(-90)" text-anchor="middle">'
        "accuracy</text>",
    ]
    for tick in (0.0, 0.5, 1.0):
        x, y = xy(tick, tick)
        parts.append(f'<text x="{x}" y="{size - pad + 13}" text-anchor="middle">{tick:g}</text>')
        parts.append(f'<text x="{pad - 4}" y="{y + 4}" text-anchor="end">{tick:g}</text>')
    for i, (name, table) in enumerate(tables.items()):
        colour = colours[i % len(colours)]
        total = sum(b.count for b in table) or 1
        points = [xy(b.confidence, b.accuracy) for b in table if b.count]
        if len(points) > 1:
            path = " ".join(f"{x:.1f},{y:.1f}" for x, y in points)
            parts.append(f'<polyline points="{path}" fill="none" stroke="{colour}"/>')
        for b in table:
            if b.count:
                x, y = xy(b.confidence, b.accuracy)
                r = 2 + 8 * np.sqrt(b.count / total)
                parts.append(
                    f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{r:.1f}" fill="{colour}" '
                    'fill-opacity="0.6"/>'
                )
        parts.append(
            f'<text x="{size - 10}" y="{pad + 14 + 16 * i}" fill="{colour}">'
            f"{html.escape(name)}</text>"
        )
    parts.append("</svg>")
    return "".join(parts)


def calibration_section(
    confidence: npt.ArrayLike,
    calibrated: npt.ArrayLike | None,
    correct: npt.ArrayLike,
    recorded: dict[str, Any] | None,
) -> tuple[str, list[str]]:
    """(HTML, markdown lines) of a run's confidences: ECE of the raw out-of-fold
    confidences and, for a calibrated run, of the calibrated ones; the reliability table and
    diagram."""
    tables = {"raw": reliability(confidence, correct, BINS)}
    ece = {"raw": expected_calibration_error(confidence, correct, BINS)}
    if calibrated is not None:
        tables["calibrated"] = reliability(calibrated, correct, BINS)
        ece["calibrated"] = expected_calibration_error(calibrated, correct, BINS)
    words = ", ".join(f"{name} {value:.3f}" for name, value in ece.items())
    method = ""
    if recorded:
        method = f" (calibrated on inner folds: {recorded.get('method')}"
        final = recorded.get("final") or {}
        if "temperature" in final:
            method += f", final temperature {final['temperature']:.3g}"
        for name, value in (recorded.get("ece_other") or {}).items():
            method += f"; {name} on the same inner folds: ECE {value:.3f}"
        method += ")"
    summary = (
        f"expected calibration error over {BINS} equal-width bins of the out-of-fold "
        f"confidences: {words}{method}"
    )
    text = reliability_text(tables)
    body = (
        f"<h3>Confidences</h3><p>{html.escape(summary)}</p><pre>"
        f"{html.escape(chr(10).join(text))}</pre>{reliability_svg(tables)}"
    )
    return body, ["", "Confidences: " + summary, "", "```", *text, "```"]


def smoothing_section(recorded: dict[str, Any]) -> tuple[str, list[str]]:
    """(HTML, markdown lines) of a run's smoothing: accuracy and macro-F1 before and after,
    per fold, the alphas chosen on inner folds, the final transition matrix's stay
    probability and the switch delays at each change of terrain."""
    mode = recorded["mode"]
    lines = [
        f"smoothing {mode} (HMM over each run's consecutive segments, transitions from the "
        "training runs, alpha chosen on inner folds)",
        f"accuracy {recorded['accuracy_before']:.3f} -> {recorded['accuracy']:.3f}, "
        f"macro-F1 {recorded['macro_f1_before']:.3f} -> {recorded['macro_f1']:.3f}",
    ]
    if "online" in recorded:
        online = recorded["online"]
        lines.append(
            f"online (forward filtering, the same alphas): accuracy {online['accuracy']:.3f}, "
            f"macro-F1 {online['macro_f1']:.3f}"
        )
    folds = " ".join(f"{a:.3f}" for a in recorded.get("fold_accuracy", []))
    alphas = " ".join(f"{a:g}" for a in recorded.get("fold_alpha", []))
    weights = " ".join(f"{w:g}" for w in recorded.get("fold_weight", []))
    lines.append(
        f"fold accuracies {folds}; alpha per fold {alphas}; emission weight per fold {weights}"
    )
    final = recorded.get("final") or {}
    if final:
        lines.append(
            f"final smoother: alpha {final['alpha']:g}, weight {final.get('weight', 1.0):g}, "
            "stay probability "
            f"{final['stay_probability']:.4f}"
        )
    switches = recorded.get("switches") or []
    table: list[str] = []
    if switches:
        online = "delay_online" in switches[0]
        table.append(
            "log          window  from -> to                 windows    raw"
            + ("  online" if online else "")
            + "  smoothed"
        )
        for s in switches[:SWITCH_ROWS]:
            change = f"{s['from']} -> {s['to']}"
            row = f"{s['log']:12} {s['position']:6}  {change:26} {s['length']:7}"
            row += f"  {_delay(s['delay_raw']):>5}"
            if online:
                row += f"  {_delay(s.get('delay_online')):>6}"
            row += f"  {_delay(s['delay_smoothed']):>8}"
            table.append(row)
        if len(switches) > SWITCH_ROWS:
            table.append(f"... {len(switches) - SWITCH_ROWS} more changes in the run record")
        table.append(
            "delay: windows after the first window of the new terrain before the prediction "
            "follows (0: at once; never: not within the new terrain's windows)"
        )
    body = "<h3>Smoothing</h3>" + "".join(f"<p>{html.escape(line)}</p>" for line in lines)
    if table:
        body += f"<pre>{html.escape(chr(10).join(table))}</pre>"
    md = ["", "Smoothing:", "", *[f"- {line}" for line in lines]]
    if table:
        md += ["", "```", *table, "```"]
    return body, md


def _delay(value: int | None) -> str:
    return "never" if value is None else str(value)
