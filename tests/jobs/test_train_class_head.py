"""`train` gives a pipeline with a class head the classes of the store's own taxonomy: a
terrain a lab moved to another class is trained under that class, not the builtin one."""

from __future__ import annotations

from pathlib import Path

from conftest import SAMPLE, ingest_cli

from terrainlog.cli import main
from terrainlog.datasets import load_dataset
from terrainlog.jobs.train import _taxonomy_settings
from terrainlog.labels.taxonomy import BUILTIN_TAXONOMY, builtin_taxonomy
from terrainlog.models.sailr_cnn import class_mapping
from terrainlog.store import Store


def test_the_class_head_follows_the_stores_taxonomy(tmp_path: Path) -> None:
    root = str(tmp_path / "store")
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", root) == 0
    create = ["dataset", "create", "w", "--segments", "window", "--folds", "3", "--store", root]
    assert main(create) == 0
    store = Store.open(root)
    dataset = load_dataset(store, "w@1")
    # no taxonomy of its own yet: the default, the builtin taxonomy's classes
    assert _taxonomy_settings(store, "sailr-cnn", {}, dataset) == {}
    builtin = builtin_taxonomy()
    ours = tmp_path / "taxonomy.yaml"  # the lab's own: ice is deformable here
    text = BUILTIN_TAXONOMY.read_text()
    ice = "  ice:\n    class: low_friction\n"
    assert ice in text
    ours.write_text(text.replace(ice, "  ice:\n    class: deformable\n"))
    assert main(["labels", "taxonomy", "--store", root, "--set", str(ours)]) == 0
    moved = class_mapping(_taxonomy_settings(store, "sailr-cnn", {}, dataset)["class_head"])
    assert moved is not None and moved["ice"] == "deformable"
    assert set(moved) <= set(dataset.classes) and len(moved) >= 4
    assert builtin.class_of("ice") != "deformable"
    assert all(moved[k] == builtin.class_of(k) for k in moved if k != "ice")
    assert _taxonomy_settings(store, "sailr-cnn", {"class_head": "none"}, dataset) == {}
    assert _taxonomy_settings(store, "minirocket", {}, dataset) == {}  # no class head
