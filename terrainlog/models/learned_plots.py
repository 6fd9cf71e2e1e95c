"""SVG figures of the learned pipelines, for reports (plain strings, no plotting library).

- `curves_svg(curves)`: training and validation loss and accuracy per epoch of each network
  (the `curves_` of a torch pipeline), the epoch kept marked; `stopping_text(curve)` says
  where training stopped and which epoch it kept.
- `attributes_svg(model, X, y)`: contrastive-attributes' reduced space, the segments as dots
  coloured by terrain, and the GMM components as one-sigma ellipses (as the seed's figures).
"""

from __future__ import annotations

from html import escape
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["attributes_svg", "curves_svg", "ellipse_axes", "stopping_text"]

WIDTH, HEIGHT, PAD = 420, 300, 36
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f")


def _scale(values: npt.ArrayLike, low: float, high: float, out: tuple[float, float]) -> Any:
    span = high - low if high > low else 1.0
    return out[0] + (np.asarray(values, dtype=np.float64) - low) / span * (out[1] - out[0])


def _frame(title: str, panels: int = 1) -> list[str]:
    """The SVG's opening, its title and the box of each of `panels` stacked panels."""
    height = HEIGHT * panels
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}" '
        f'viewBox="0 0 {WIDTH} {height}" font-family="sans-serif" font-size="11">',
        f'<text x="{PAD}" y="16">{escape(title)}</text>',
    ]
    for i in range(panels):
        parts.append(f'<rect x="{PAD}" y="{PAD + i * HEIGHT}" width="{WIDTH - 2 * PAD}" '
                     f'height="{HEIGHT - 2 * PAD}" fill="none" stroke="#999"/>')  # fmt: skip
    return parts


def _polyline(xs: Any, ys: Any, colour: str, dash: str = "") -> str:
    points = " ".join(f"{x:.1f},{y:.1f}" for x, y in zip(xs, ys, strict=True))
    extra = f' stroke-dasharray="{dash}"' if dash else ""
    return f'<polyline points="{points}" fill="none" stroke="{colour}"{extra}/>'


def _panel(
    curves: list[dict[str, Any]], keys: tuple[str, str], top: float, epochs: int, offset: int
) -> list[str]:
    """Polylines of `keys` (training solid, validation dashed) of each curve in the panel
    whose frame starts `offset` pixels down, values 0 .. `top`; the kept epoch as a line."""
    xs_range, ys_range = (PAD, WIDTH - PAD), (offset + HEIGHT - PAD, offset + PAD)
    parts = []
    for i, curve in enumerate(curves):
        colour = COLOURS[i % len(COLOURS)]
        for key, dash in zip(keys, ("", "4 3"), strict=True):
            values = np.asarray(curve.get(key) or [], dtype=np.float64)
            if len(values):
                xs = _scale(np.arange(1, len(values) + 1.0), 1.0, float(epochs), xs_range)
                parts.append(_polyline(xs, _scale(values, 0.0, top, ys_range), colour, dash))
        best = int(curve.get("best_epoch") or 0)
        if best and curve.get("val_loss"):
            x = float(_scale(np.asarray([float(best)]), 1.0, float(epochs), xs_range)[0])
            parts.append(f'<line x1="{x:.1f}" y1="{offset + PAD}" x2="{x:.1f}" '
                         f'y2="{offset + HEIGHT - PAD}" stroke="{colour}" stroke-opacity="0.5"'
                         ' class="kept"/>')  # fmt: skip
    return parts


def stopping_text(curve: dict[str, Any]) -> str:
    """Where a network's training stopped and which epoch it kept, in words."""
    ran = len(curve.get("train_loss") or [])
    unit = "epochs" if curve.get("val_loss") else "iterations"
    best = int(curve.get("best_epoch") or 0)
    if not curve.get("val_loss") or not best:
        return f"{ran} {unit}, no validation split (the last weights kept)"
    losses, accuracies = curve["val_loss"], curve.get("val_accuracy") or []
    kept = f"kept epoch {best} (validation loss {losses[best - 1]:.3f}"
    kept += f", accuracy {accuracies[best - 1]:.3f})" if accuracies else ")"
    limit = int(curve.get("max_epochs") or 0)
    if limit and ran < limit:
        how = f"early stopping after epoch {ran} of at most {limit}"
    else:
        how = f"ran all {ran} epochs"
    return f"{how}; {kept}"


def curves_svg(curves: list[dict[str, Any]], title: str = "training curves") -> str:
    """Two panels per run of a learned pipeline: loss per epoch (above) and terrain accuracy
    per epoch (below; solid: training, dashed: validation, one colour per network), with a
    line at the epoch whose weights were kept. Curves without accuracies (the contrastive
    encoders: loss per iteration) get the loss panel only."""
    losses = [c[k] for c in curves for k in ("train_loss", "val_loss") if c.get(k)]
    accuracies = [c[k] for c in curves for k in ("train_accuracy", "val_accuracy") if c.get(k)]
    panels = 2 if accuracies else 1
    parts = _frame(title, panels)
    if not losses:
        return "\n".join([*parts, "</svg>"])
    top = max(max(v) for v in losses)
    epochs = max(len(v) for v in losses)
    unit = "epoch" if any(c.get("val_loss") for c in curves) else "iteration"
    parts += _panel(curves, ("train_loss", "val_loss"), top, epochs, 0)
    parts.append(f'<text x="{PAD}" y="{HEIGHT - 10}">loss 0 .. {top:.3g} over {unit} 1 .. '
                 f"{epochs}; solid: training, dashed: validation</text>")  # fmt: skip
    if accuracies:
        parts += _panel(curves, ("train_accuracy", "val_accuracy"), 1.0, epochs, HEIGHT)
        parts.append(f'<text x="{PAD}" y="{2 * HEIGHT - 10}">terrain accuracy 0 .. 1 over '
                     f"{unit} 1 .. {epochs}; vertical line: the epoch kept</text>")  # fmt: skip
    return "\n".join([*parts, "</svg>"])


def ellipse_axes(covariance: npt.ArrayLike) -> tuple[float, float, float]:
    """(one-sigma semi-axis along the first eigenvector, the other, its angle in degrees)
    of a 2 x 2 covariance."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64)[:2, :2])
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    angle = float(np.degrees(np.arctan2(vectors[1, 0], vectors[0, 0])))
    return float(np.sqrt(max(values[0], 0.0))), float(np.sqrt(max(values[1], 0.0))), angle


def attributes_svg(model: Any, X: object, y: npt.ArrayLike, title: str = "") -> str:
    """The first two reduced coordinates of each segment, coloured by its label, with the
    GMM components' one-sigma ellipses and centres."""
    points = model.embed(X)
    labels = np.asarray(y).astype(str)
    if points.shape[1] < 2:
        points = np.concatenate([points, np.zeros((len(points), 1))], axis=1)
    parts = _frame(title or "terrain attributes: GMM components (one sigma)")
    box = (PAD, WIDTH - PAD), (HEIGHT - PAD, PAD)
    sx = (box[0][1] - box[0][0]) / 1.0
    sy = (box[1][0] - box[1][1]) / 1.0
    for i, terrain in enumerate(sorted(set(labels))):
        colour = COLOURS[i % len(COLOURS)]
        for px, py in points[labels == terrain][:, :2]:
            parts.append(f'<circle cx="{PAD + px * sx:.1f}" cy="{HEIGHT - PAD - py * sy:.1f}" '
                         f'r="2" fill="{colour}" fill-opacity="0.5"/>')  # fmt: skip
        row, column = divmod(i, 4)  # the legend: rows of four under the frame
        parts.append(f'<text x="{PAD + 90 * column}" y="{HEIGHT - PAD + 14 + 11 * row}" '
                     f'fill="{colour}" font-size="9">{escape(terrain)}</text>')  # fmt: skip
    to_pixels = np.diag([sx, -sy])  # y grows downwards in SVG
    for mean, cov in zip(model.gmm_means_, model.gmm_covariances_, strict=True):
        a, b, angle = ellipse_axes(to_pixels @ np.asarray(cov)[:2, :2] @ to_pixels)
        cx, cy = PAD + mean[0] * sx, HEIGHT - PAD - (mean[1] if len(mean) > 1 else 0.0) * sy
        parts.append(f'<ellipse cx="{cx:.1f}" cy="{cy:.1f}" rx="{a:.1f}" ry="{b:.1f}" '
                     f'transform="rotate({angle:.1f} {cx:.1f} {cy:.1f})" fill="none" '
                     'stroke="#000"/>')  # fmt: skip
        parts.append(f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="3" fill="#000"/>')
    return "\n".join([*parts, "</svg>"])
