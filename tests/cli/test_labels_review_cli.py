"""`terrainlog labels agreement | disagreements | span | span-undo | spans`, and review events
through `labels add --origin review`, `labels list` and `dataset create`: the commands run
for real on an ingested BorealTC sample."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import SAMPLE, ingest_cli
from sklearn.metrics import cohen_kappa_score

from terrainlog.cli import main
from terrainlog.store import Store


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("labels-review") / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "store"
    shutil.copytree(template, copy)
    return copy


def _windows(root: Path, log: str = "SNOW/00") -> list[str]:
    store = Store.open(root)
    (log_id,) = [r["log_id"] for r in store.logs_table().to_pylist() if r["name"] == log]
    rows = [
        r
        for r in store.segments_table().to_pylist()
        if r["log_id"] == log_id and r["kind"] == "window"
    ]
    return [r["segment_id"] for r in sorted(rows, key=lambda r: r["start_index"])]


def _cli(capsys: pytest.CaptureFixture[str], *argv: str, code: int = 0) -> str:
    assert main(list(argv)) == code, capsys.readouterr().err
    return capsys.readouterr().out


def test_agreement_disagreements_and_a_review(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    s = ["--store", str(root)]
    seg = _windows(root)[:4]
    a_says = ["snow", "snow", "ice", "snow"]
    b_says = ["snow", "ice", "ice", "asphalt"]
    for i, (a, b) in enumerate(zip(a_says, b_says, strict=True)):
        _cli(capsys, "labels", "add", a, seg[i], "--author", "ana", *s)
        _cli(capsys, "labels", "add", b, seg[i], "--author", "benedict-longname", *s)
    _cli(capsys, "labels", "add", "ice", seg[0], "--author", "cy", *s)
    out = _cli(capsys, "labels", "agreement", *s).splitlines()
    assert out[:4] == [
        "author             segments  events",
        "ana                       4       4",
        "benedict-longname         4       4",
        "cy                        1       1",
    ]
    kappa = cohen_kappa_score(a_says, b_says)
    assert out[5].split() == ["authors", "segments", "agree", "observed", "kappa"]
    assert out[6].split() == ["ana", "/", "benedict-longname", "4", "2", "0.500", f"{kappa:.3f}"]
    assert out[-1] == "3 segments people label differently, 0 settled by a review"
    doc = json.loads(_cli(capsys, "labels", "agreement", "--json", *s))
    assert set(doc) == {"authors", "pairs", "disagreements", "settled"}
    pair = doc["pairs"][0]
    assert pair["authors"] == ["ana", "benedict-longname"]
    assert (pair["segments"], pair["agree"], pair["observed"]) == (4, 2, 0.5)
    assert pair["kappa"] == pytest.approx(kappa)
    assert doc["pairs"][1] == {
        "authors": ["ana", "cy"], "segments": 1, "agree": 0, "observed": 0.0, "kappa": 0.0,
    }  # fmt: skip

    listed = [
        json.loads(line)
        for line in _cli(capsys, "labels", "disagreements", "--json", *s).splitlines()
    ]
    assert [d["segment_id"] for d in listed] == sorted([seg[0], seg[1], seg[3]])
    first = next(d for d in listed if d["segment_id"] == seg[0])
    assert [(x["author"], x["label"]) for x in first["labels"]] == [
        ("ana", "snow"), ("benedict-longname", "snow"), ("cy", "ice"),
    ]  # fmt: skip
    assert first["review"] is None and first["settled"] is False

    # a reviewer settles seg[1]: it decides the label under latest and human, and datasets
    _cli(capsys, "labels", "add", "ice", seg[1], "--origin", "review", "--author", "rev", *s)
    text = _cli(capsys, "labels", "disagreements", "--settled", *s).splitlines()
    assert text[-1] == "2 open disagreements, 1 settled"
    (settled,) = [line for line in text if line.startswith(seg[1])]
    assert " settled " in settled and settled.endswith("review: rev ice")
    for rule in ("latest", "human"):
        rows = _cli(capsys, "labels", "list", "--rule", rule, "--json", *s).splitlines()
        mine = [json.loads(r) for r in rows if seg[1] in r]
        assert [(r["label"], r["origin"], r["author"]) for r in mine] == [("ice", "review", "rev")]
    create = ["dataset", "create", "r", "--segments", "window", "--filter", "origin == review"]
    doc = json.loads(_cli(capsys, *create, "--folds", "1", "--json", *s))
    assert (doc["segments"], doc["label_counts"]) == (1, [{"label": "ice", "count": 1}])
    assert "settled by a review" in _cli(capsys, "labels", "agreement", *s)

    # a later differing label reopens it
    _cli(capsys, "labels", "add", "asphalt", seg[1], "--author", "ana", *s)
    reopened = [
        json.loads(line)
        for line in _cli(capsys, "labels", "disagreements", "--json", *s).splitlines()
    ]
    again = next(d for d in reopened if d["segment_id"] == seg[1])
    assert again["open_labels"] == ["asphalt", "ice"] and again["review"]["author"] == "rev"


def test_span_span_undo_and_spans(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = ["--store", str(root)]
    out = _cli(capsys, "labels", "span", "SNOW/00", "2", "8", "gravel", "--author", "ana", *s)
    assert out.startswith("span ") and out.rstrip().endswith(
        "gravel over 2..8 s of SNOW/00 (samples 200..800); 5 window segments labelled (author ana)"
    )
    span_id = out.split()[1].rstrip(":")
    doc = json.loads(
        _cli(
            capsys,
            "labels",
            "span",
            "ICE/11",
            "1",
            "4",
            "ice",
            "--author",
            "ben",
            "--kind",
            "patch",
            "--min-overlap",
            "1",
            "--json",
            *s,
        )
    )
    assert doc["span"]["kind"] == "patch" and doc["span"]["author"] == "ben"
    assert all(x["overlap"] == 1.0 and x["label"] == "ice" for x in doc["segments"])
    listed = [
        json.loads(line) for line in _cli(capsys, "labels", "spans", "--json", *s).splitlines()
    ]
    assert [x["span_id"] for x in listed] == [span_id, doc["span"]["span_id"]]
    assert _cli(capsys, "labels", "spans", "--log", "ICE/11", *s).splitlines()[-1] == "1 span"
    undone = _cli(capsys, "labels", "span-undo", span_id, "--author", "cy", *s)
    assert undone == f"span {span_id} undone: 5 segments put back (author cy)\n"
    assert main(["labels", "span-undo", span_id, "--author", "cy", *s]) == 1
    assert "was undone already" in capsys.readouterr().err
    assert _cli(capsys, "labels", "spans", *s).splitlines()[-1] == "1 span"
    every = _cli(capsys, "labels", "spans", "--all", *s).splitlines()
    assert every[-1] == "3 spans" and every[-2].split()[-1] == span_id
    assert main(["labels", "span", "ICE/11", "1", "40", "ice", "--author", "a", *s]) == 1
    assert "is not an interval inside the log" in capsys.readouterr().err
    verified = json.loads(_cli(capsys, "store", "verify", "--json", *s))
    assert verified["faults"] == []


@pytest.mark.parametrize("action", ["agreement", "disagreements", "span", "span-undo", "spans"])
def test_each_new_action_has_help(action: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["labels", action, "--help"])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: terrainlog labels {action}")
