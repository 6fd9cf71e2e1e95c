"""`terrainlog labels add|clear|list|history` through the command group."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from labelsupport import labels, sample_store, segment_ids
from taxonomy_messages import label_outside

from terrainlog.store import Store


@pytest.fixture
def root(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sample_store(tmp_path_factory, tmp_path)


@pytest.mark.parametrize(
    "words", [[], ["add"], ["clear"], ["import"], ["export"], ["list"], ["history"], ["taxonomy"]]
)
def test_every_action_has_help(words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        labels(*words, "--help")
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: terrainlog labels {' '.join(words)}")


def test_add_clear_history_list(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = segment_ids(root)[:2]
    store = ("--store", str(root))
    assert labels("add", "snow", a, b, "--author", "ana", "--confidence", "0.9",
                  "--attr", "softness=0.6", "--note", "deep", *store) == 0  # fmt: skip
    assert capsys.readouterr().out == ("2 label events appended: snow (author ana, origin human)\n")
    assert labels("clear", a, "--author", "ben", *store) == 0
    assert capsys.readouterr().out == (
        "1 label events appended: cleared (author ben, origin human)\n"
    )
    assert labels("history", a, "--json", *store) == 0
    history = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(h["label"], h["author"]) for h in history][-2:] == [("snow", "ana"), (None, "ben")]
    assert history[-2]["attributes"] == '{"softness": 0.6}'
    assert labels("history", a, *store) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-2].endswith(
        'snow         human    ana confidence 0.90  attributes: {"softness": 0.6}  note: deep'
    )
    assert lines[-1].endswith("(cleared)    human    ben")
    assert labels("list", "--rule", "human", *store) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "1 labelled segments (rule human)"
    assert out[0].startswith(b) and "snow         deformable     human (0.90)" in out[0]
    assert labels("list", "--rule", "human", "--json", *store) == 0
    (row,) = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert (row["segment_id"], row["label"], row["class"], row["kind"]) == (
        b, "snow", "deformable", "window",
    )  # fmt: skip


def test_list_counts_and_filters(root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert labels("list", "--counts", "--store", str(root)) == 0
    assert capsys.readouterr().out.splitlines() == [
        "asphalt     high_friction  491",
        "snow        deformable     365",
        "flooring    high_friction  76",
        "sandy_loam  granular       14",
        "ice         low_friction   13",
        "959 labelled segments",
    ]
    patches = [s for s in Store.open(root).segments_table().to_pylist() if s["kind"] == "patch"]
    assert labels("list", "--kind", "patch", "--store", str(root)) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == f"{sum(bool(s['label']) for s in patches)} labelled segments (rule latest)"
    assert all("  patch " in line for line in out[:-1])
    log = patches[0]["log_id"]
    assert labels("list", "--log", log[:6], "--json", "--store", str(root)) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rows and {r["log_id"] for r in rows} == {log}


def test_add_rejects_what_the_taxonomy_lacks(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seg = segment_ids(root)[0]
    code = labels("add", "lava", seg, "abc", "--attr", "softness=3", "--author", "a",
                  "--store", str(root))  # fmt: skip
    assert code == 1
    assert capsys.readouterr().err.splitlines() == [
        "terrainlog: error: invalid label events; nothing appended",
        f"  segment {seg}, segment abc: {label_outside(root, 'lava')}",
        f"  segment {seg}, segment abc: attribute softness 3 outside [0, 1]",
        "  segment abc: no segment 'abc' in the store",
    ]
    assert labels("add", "ice", seg, "--attr", "softness", "--store", str(root)) == 1
    assert capsys.readouterr().err == (
        "terrainlog: error: --attr 'softness': expected NAME=NUMBER, e.g. softness=0.4\n"
    )
    assert labels("add", "ice", seg, "--origin", "robot", "--author", "a",
                  "--store", str(root)) == 1  # fmt: skip
    message = "origin 'robot' is not source, human, review or model:<run id>"
    assert message in capsys.readouterr().err


def test_author_defaults_to_the_environment(
    root: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TERRAINLOG_AUTHOR", "robin")
    assert labels("add", "ice", segment_ids(root)[0], "--store", str(root)) == 0
    assert "(author robin, origin human)" in capsys.readouterr().out


def test_history_of_an_unlabelled_segment_is_an_error(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert labels("history", "nothing", "--store", str(root)) == 1
    assert capsys.readouterr().err == (
        f"terrainlog: error: {root}: no label events for segment 'nothing'\n"
    )


def test_a_missing_store_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert labels("list", "--store", str(tmp_path / "none")) == 1
    assert "not a terrainlog store" in capsys.readouterr().err
