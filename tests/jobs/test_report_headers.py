"""The report's confusion matrix has room for long class names: drawn by Debian's chromium,
every name (row names on the left, column names rotated above) lies inside the SVG, clear of
the cells and of the caption."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from harness import browser, chromium_path

from terrainlog.evaluation import score
from terrainlog.jobs.report import confusion_svg

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(chromium_path() is None, reason="no chromium: apt-get install -y chromium"),
]

CLASSES = [
    ("asphalt", "unploughed"),
    ("unploughed", "grass", "snow", "sandy_loam"),
    ("ice", "WWW_MMM_wet_meadow_with_leaves", "gravel"),
]

BOXES = """() => {
  const rect = (e) => { const r = e.getBoundingClientRect();
    return {left: r.left, right: r.right, top: r.top, bottom: r.bottom}; };
  return [...document.querySelectorAll("svg.confusion")].map((svg) => ({
    svg: rect(svg),
    cells: [...svg.querySelectorAll("rect")].map(rect),
    texts: [...svg.querySelectorAll("text")].map((t) => ({text: t.textContent,
      rotated: t.hasAttribute("transform"), anchor: t.getAttribute("text-anchor"),
      box: rect(t)})),
  }));
}"""


def _inside(box: dict[str, float], outer: dict[str, float], slack: float = 0.5) -> bool:
    return (
        box["left"] >= outer["left"] - slack
        and box["right"] <= outer["right"] + slack
        and box["top"] >= outer["top"] - slack
        and box["bottom"] <= outer["bottom"] + slack
    )


def _figures(tmp_path: Path) -> list[dict[str, Any]]:
    page_html = "<!doctype html><meta charset=utf-8><body style='margin:0'>"
    for classes in CLASSES:
        k = len(classes)
        true = [i for i in range(k) for _ in range(3)]
        predicted = [(i + (n == 0)) % k for i in range(k) for n in range(3)]
        page_html += f"<div>{confusion_svg(score(true, predicted, classes))}</div>"
    with browser() as chromium:
        page = chromium.new_page(viewport={"width": 1400, "height": 1600})
        page.set_content(page_html)
        figures: list[dict[str, Any]] = page.evaluate(BOXES)
        shot = os.environ.get("TERRAINLOG_REPORT_SHOT")
        page.screenshot(path=shot or str(tmp_path / "confusion.png"), full_page=True)
        page.close()
    return figures


def test_long_class_names_fit_the_confusion_matrix(tmp_path: Path) -> None:
    figures = _figures(tmp_path)
    assert len(figures) == len(CLASSES)
    for classes, figure in zip(CLASSES, figures, strict=True):
        svg, cells = figure["svg"], figure["cells"]
        grid = {
            "left": min(c["left"] for c in cells),
            "right": max(c["right"] for c in cells),
            "top": min(c["top"] for c in cells),
            "bottom": max(c["bottom"] for c in cells),
        }
        names = [t for t in figure["texts"] if t["text"] in classes]
        rows = [t for t in names if t["anchor"] == "end"]
        columns = [t for t in names if t["rotated"]]
        assert [t["text"] for t in rows] == [t["text"] for t in columns] == list(classes)
        for t in figure["texts"]:
            assert _inside(t["box"], svg), (classes, t["text"], t["box"], svg)
        for t in rows:  # left of the grid
            assert t["box"]["right"] <= grid["left"], (t["text"], t["box"], grid)
        for t in columns:  # above the grid
            assert t["box"]["bottom"] <= grid["top"], (t["text"], t["box"], grid)
        (caption,) = [t for t in figure["texts"] if t["text"].startswith("true")]
        for t in columns:  # the caption is clear of every column name
            apart = (
                caption["box"]["right"] <= t["box"]["left"]
                or caption["box"]["bottom"] <= t["box"]["top"]
            )
            assert apart, (t["text"], t["box"], caption["box"])
