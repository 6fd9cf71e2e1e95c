"""The labelling UI on a store in a bucket: a person labels in a real chromium, the event lands
in the bucket's labels table under their name, and the page's claim lives in the bucket."""

from __future__ import annotations

import re
from typing import Any

import pyarrow.compute as pc
import pytest
from conftest import SAMPLE, ingest_cli, new_bucket
from harness import LabelServer, browser, chromium_path, open_ui, press, wait_saved

from terrainlog.labels import read_events
from terrainlog.store import Store

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(chromium_path() is None, reason="needs chromium (apt-get install chromium)"),
]


def shown_segment(page: Any) -> str:
    """The id of the segment the page shows."""
    text = str(page.locator("text=/segment [0-9a-f]{16}/").first.inner_text())
    found = re.search(r"segment ([0-9a-f]{16})", text)
    assert found, text
    return found.group(1)


def test_a_label_made_in_the_browser_lands_in_the_bucket(moto_endpoint: str) -> None:
    uri = f"s3://{new_bucket(moto_endpoint)}/lab/store"
    assert ingest_cli(str(SAMPLE / "ICE"), "--profile", "husky-borealtc", "--store", uri) == 0
    store = Store.open(uri)
    claims = store.root / "ui" / "claims"
    with LabelServer(uri, "--segments", "window") as server, browser() as chromium:
        page = open_ui(chromium, server.url, author="ines")
        segment = shown_segment(page)
        assert any(segment in p.name for p in claims.rglob("*")), "the page's claim"
        press(page, "1")
        wait_saved(page, timeout_s=60)  # a commit to the bucket: requests slow under load
    events = read_events(Store.open(uri))
    mine = events.filter(pc.equal(events.column("author"), "ines")).to_pylist()
    assert [e["segment_id"] for e in mine] == [segment]
    assert mine[0]["origin"] == "human" and mine[0]["label"]
