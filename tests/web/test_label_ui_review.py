"""Reviewer mode in a real chromium at 1600x1000 against an in-process `LabelApp`: two
authors labelled six windows and disagree on two; the page lists both disagreements with
every author's label, shows each pair's agreement (the kappa `terrainlog labels agreement
--json` prints), settles the shown one with a terrain key (a `review` event in the store),
moves on to the other, and follows labels another writer appends meanwhile.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pytest
from harness import blur, input_in_row, press, wait_ready, wait_saved
from review_support import window_store
from ui_support import (
    BROWSER_TEST,
    events_by,
    one_page,
    only_view,
    serving,
    shown_segment,
    wait_for,
)

from terrainlog.cli import main
from terrainlog.label_ui.app import ClientView, LabelApp
from terrainlog.labels.agreement import disagreements
from terrainlog.labels.events import LabelEvent, commit_events, read_events
from terrainlog.labels.taxonomy import ensure_taxonomy
from terrainlog.store import Store

pytest_plugins = ["ui_fixtures"]  # chromium
pytestmark = BROWSER_TEST
WAIT_S = 60.0  # generous: a loaded machine draws slowly
ANN = (0, 1, 2, 1, 0, 1)  # terrain indices per window (of the taxonomy's first three)
BOB = (0, 2, 2, 0, 0, 1)  # disagrees with ann on windows 1 and 3


def windows(store: Path) -> list[str]:
    table = Store.open(store).segments_table()
    rows = table.filter(pc.equal(table.column("kind"), "window")).to_pylist()
    return [r["segment_id"] for r in sorted(rows, key=lambda r: r["start_index"])]


def terrains(store: Path) -> list[str]:
    return list(ensure_taxonomy(Store.open(store)).terrains)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = window_store(tmp_path_factory, "ui-review")
    names, ids = terrains(root), windows(root)
    opened = Store.open(root)
    for author, said in (("ann", ANN), ("bob", BOB)):
        commit_events(opened, [LabelEvent(ids[i], names[t], author) for i, t in enumerate(said)])
    return root


@pytest.fixture(scope="module")
def app(store: Path) -> Iterator[LabelApp]:
    with serving(store, kind="window") as running:
        yield running


@pytest.fixture(scope="module")
def page(app: LabelApp, chromium: Any) -> Iterator[Any]:
    with one_page(app, chromium, author="rev") as opened:
        yield opened


@pytest.fixture
def view(app: LabelApp, page: Any) -> ClientView:
    return only_view(app, page, timeout_s=WAIT_S)


PAGE_REVIEW = """() => {
  const table = document.querySelector('.tl-agreement');
  return {
    open: table ? Number(table.dataset.open) : null,
    settled: table ? Number(table.dataset.settled) : null,
    pairs: [...document.querySelectorAll('.tl-pair')].map(r => ({
      pair: r.dataset.pair, kappa: r.dataset.kappa === '' ? null : Number(r.dataset.kappa),
      segments: Number(r.dataset.segments), agree: Number(r.dataset.agree),
      shown: r.querySelector('.tl-kappa').textContent.trim(),
    })),
    listed: [...document.querySelectorAll('.tl-disagreement')].map(d => ({
      segment: d.dataset.tlSegment, text: d.textContent,
    })),
  };
}"""


def cli_agreement(store: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    capsys.readouterr()
    assert main(["labels", "agreement", "--store", str(store), "--json"]) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def assert_same_figures(shown: dict[str, Any], printed: dict[str, Any]) -> None:
    """The page's pairs and counts are the command's, kappa to the last digit."""
    by_pair = {"|".join(p["authors"]): p for p in printed["pairs"]}
    assert sorted(p["pair"] for p in shown["pairs"]) == sorted(by_pair)
    for row in shown["pairs"]:
        expected = by_pair[row["pair"]]
        assert (row["segments"], row["agree"]) == (expected["segments"], expected["agree"])
        assert row["kappa"] == expected["kappa"], (row, expected)
        if expected["kappa"] is not None:
            assert row["shown"] == f"{expected['kappa']:.3f}"
    assert (shown["open"], shown["settled"]) == (printed["disagreements"], printed["settled"])


def test_a_reviewer_settles_a_disagreement_and_the_page_agrees_with_the_command(
    app: LabelApp,
    page: Any,
    view: ClientView,
    store: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    names, ids = terrains(store), windows(store)
    before = disagreements(read_events(Store.open(store)))  # the fixture's two, and any since
    disputed = [d.segment_id for d in before]
    assert {ids[1], ids[3]} <= set(disputed)
    printed = cli_agreement(store, capsys)
    if view.review_panel.active:  # another test left it on: anew, as a reviewer starting
        input_in_row(page, "Reviewer mode").click()
        wait_for(lambda: not view.review_panel.active, timeout_s=WAIT_S, what="mode off")
    input_in_row(page, "Reviewer mode").click()
    blur(page)  # keys go to the page, not the checkbox
    shown = wait_for(
        lambda: (r := page.evaluate(PAGE_REVIEW))["pairs"] and r["open"] == len(disputed) and r,
        timeout_s=WAIT_S,
        what="the disagreements and the pairs listed",
    )
    assert [d["segment"] for d in shown["listed"]] == disputed
    for item in shown["listed"]:
        i = ids.index(item["segment"])
        assert f"ann {names[ANN[i]]}" in item["text"] and f"bob {names[BOB[i]]}" in item["text"]
    ann_bob = next(p for p in printed["pairs"] if p["authors"] == ["ann", "bob"])
    assert ann_bob["kappa"] is not None and ann_bob["segments"] == len(ANN)
    assert_same_figures(shown, printed)
    target = wait_for(  # the first, unless the page showed one of them already
        lambda: (s := shown_segment(page)) in disputed and s,
        timeout_s=WAIT_S,
        what="a disagreement open",
    )
    at = disputed.index(target)
    rest = disputed[at + 1 :] + disputed[:at]  # the order the page goes on in
    page.locator(".tl-review", has_text="This segment").wait_for(timeout=60_000)

    settled_to = names[2]
    wait_ready(page, timeout_s=WAIT_S)
    press(page, "3")  # reviewer mode: the third terrain's key settles
    wait_saved(page, f"settled segment {target[:10]} → {settled_to}", timeout_s=WAIT_S)
    reviews = [e for e in events_by(store, "rev") if e["segment_id"] == target]
    assert [(e["origin"], e["label"]) for e in reviews][-1:] == [("review", settled_to)]
    left = [d for d in disputed if d != target]
    assert [d.segment_id for d in disagreements(read_events(Store.open(store)))] == left
    assert app.queue.labels[target] == settled_to  # the review decides what it shows
    assert app.queue.label_authors[target] == "rev"
    wait_for(
        lambda: shown_segment(page) == rest[0],
        timeout_s=WAIT_S,
        what="on to the next disagreement",
    )
    after = wait_for(
        lambda: (r := page.evaluate(PAGE_REVIEW))["settled"] == printed["settled"] + 1 and r,
        timeout_s=WAIT_S,
        what="the page's figures after the review",
    )
    assert [d["segment"] for d in after["listed"]] == left
    assert_same_figures(after, cli_agreement(store, capsys))


def test_the_figures_follow_labels_another_writer_appends(
    app: LabelApp, page: Any, view: ClientView, store: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not view.review_panel.active:
        input_in_row(page, "Reviewer mode").click()
        blur(page)
    names, ids = terrains(store), windows(store)
    said = [LabelEvent(ids[i], names[(i + 1) % 3], "cy") for i in range(4)]
    commit_events(Store.open(store), said)  # another writer: the server's poll finds them
    shown = wait_for(
        lambda: (r := page.evaluate(PAGE_REVIEW)) and len(r["pairs"]) == 3 and r,
        timeout_s=WAIT_S,
        what="the pairs with cy",
    )
    assert_same_figures(shown, cli_agreement(store, capsys))
    assert any("cy" in d["text"] for d in shown["listed"])
