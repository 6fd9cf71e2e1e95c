"""A log ingested while a label server runs reaches an open page in a real chromium: its
name joins the Log filter, and its segments open and draw (the server's log views learn
the log too), while the page stays on the segment it showed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from conftest import ingest_cli
from harness import wait_ready
from ui_support import BROWSER_TEST, one_page, only_view, serving, shown_segment, wait_for

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "sample" / "borealtc"


def ingest(root: Path, run: str) -> None:
    assert ingest_cli(str(SAMPLE / run), "--profile", "husky-borealtc", "--store", str(root)) == 0


def test_a_log_ingested_while_the_page_is_open_reaches_it(chromium: Any, tmp_path: Path) -> None:
    root = tmp_path / "store"
    ingest(root, "ASPHALT")
    with serving(root, kind="patch") as app, one_page(app, chromium, author="noa") as page:
        view = only_view(app, page, timeout_s=60)
        before = shown_segment(page)
        assert "SNOW/00" not in view.queue_panel.log_filter.options
        ingest(root, "SNOW")  # as another process's `terrainlog ingest`
        wait_for(
            lambda: "SNOW/00" in view.queue_panel.log_filter.options,
            timeout_s=60,
            what="the new log in the page's Log filter",
        )
        assert shown_segment(page) == before  # the page stayed where it was
        new = [s for s in view.order_ids if app.queue.row(s).log_name == "SNOW/00"]
        assert new  # in this page's order
        view.open_segment(new[0])
        wait_for(lambda: shown_segment(page) == new[0], timeout_s=60, what="the new log's segment")
        wait_ready(page, timeout_s=60)  # its plots drawn
