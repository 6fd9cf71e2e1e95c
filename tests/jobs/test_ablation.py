"""`terrainlog ablation`: pipelines on named sensor groups of a dataset version, one table.

On the bundled BorealTC sample's 5 s wheel windows with step targets (see
test_train_steps.py); one run per terrain, so untestable classes are left unscored.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import snapshot
from step_store import step_store

from terrainlog.cli import main
from terrainlog.jobs.ablation import AblationError, group_rows, parse_group, run_ablation
from terrainlog.models.registry import PIPELINES
from terrainlog.store import Store

GROUPS = ["--group", "current=wheels/*.current", "--group", "speed=wheels/*speed*"]


@pytest.fixture(scope="module")
def ingested(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return step_store(tmp_path_factory.mktemp("ablation") / "store")


@pytest.fixture
def root(ingested: Path, tmp_path: Path) -> Path:
    shutil.copytree(ingested, tmp_path / "store")
    return tmp_path / "store"


def test_the_command_prints_one_row_per_group(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _tables_and_objects(root)
    argv = ["ablation", "--store", str(root), "--dataset", "steps@1", "--pipelines", "minirocket"]
    argv += [*GROUPS, "--param", "minirocket:n_kernels=84", "--allow-untestable", "--json"]
    assert main(argv) == 0
    table = json.loads(capsys.readouterr().out)
    cells = {c["group"]: c for c in table["cells"]}
    assert set(cells) == {"current", "speed"}
    assert cells["current"]["rows"] == 2 and cells["speed"]["rows"] >= 2
    for cell in cells.values():
        assert 0 <= cell["test_step_accuracy"] <= 1 and 0 <= cell["train_step_accuracy"] <= 1
    assert _tables_and_objects(root) == before  # nothing written (read caches may be)


def _tables_and_objects(root: Path) -> dict[str, tuple[int, int]]:
    return {k: v for k, v in snapshot(root).items() if k.startswith(("tables/", "objects/"))}


def test_bad_groups_and_params_are_one_line_errors(
    root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["ablation", "--store", str(root), "--dataset", "steps@1", "--pipelines", "minirocket"]
    assert main([*base, "--group", "touch=taxels/*", "--allow-untestable"]) == 1
    assert "group touch: pattern 'taxels/*' matches none" in capsys.readouterr().err
    assert main([*base, *GROUPS, "--param", "n_kernels=84"]) == 1
    assert "expected PIPELINE:KEY=VALUE" in capsys.readouterr().err
    assert main([*base, "--group", "nothing"]) == 1
    assert "expected NAME=PATTERN" in capsys.readouterr().err


def test_group_rows_keep_the_datasets_order() -> None:
    names = ("imu/a.x", "taxels/lf.normal_0", "taxels/rf.normal_0", "joints/lf.position")
    group = parse_group("few=joints/*,taxels/*.normal_0")
    assert group_rows(names, group) == [1, 2, 3]
    with pytest.raises(AblationError, match="pattern 'wheels/\\*' matches none"):
        group_rows(names, parse_group("w=wheels/*"))


@pytest.mark.skipif(
    "puppy-lr" not in PIPELINES,
    reason="the registry does not merge terrainlog.models.puppy_registry.PUPPY_PIPELINES yet",
)
def test_puppy_pipelines_in_an_ablation(root: Path) -> None:
    groups = [parse_group("current=wheels/*.current"), parse_group("all=wheels/*")]
    table = run_ablation(
        Store.open(root),
        "steps@1",
        ["puppy-lr", "puppy-rc"],
        groups,
        params={"puppy-rc": {"n_nodes": "20"}},
        allow_untestable=True,
    )
    assert len(table.cells) == 4
    assert "train puppy-rc" in table.text()
