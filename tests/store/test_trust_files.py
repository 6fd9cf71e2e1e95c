"""Other files the store reads back: a taxonomy that is not UTF-8 or holds a `!!python` tag,
junk under ui/claims/, and forged runs offered to `models promote`. Each is named by `store
verify` or refused with one error, and nothing changes."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from store_helpers import ingest_into, run_cli

from terrainlog.label_ui.claims import ClaimBook
from terrainlog.store import Store
from terrainlog.store.verify import verify_root


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("trust-files") / "store"
    ingest_into(root, SAMPLE / "ICE")
    return root


@pytest.fixture
def root(template: Path, tmp_path: Path) -> Path:
    shutil.copytree(template, tmp_path / "store")
    return tmp_path / "store"


def faults(root: Path) -> list[tuple[str, str]]:
    return [(f.code, Path(f.path).name) for f in verify_root(root)[1]]


def one_error(done: Any, fragment: str) -> None:
    assert done.returncode == 1, done.stdout + done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("terrainlog: error: "), done.stderr
    assert fragment in lines[0]


TAXONOMIES = {
    "not-utf8": b"terrains:\n  ice: {class: hard}\n  \xff\xfe\xfa: {class: hard}\n",
    "python-tag": b"terrains:\n  ice: !!python/object/apply:os.system [echo owned]\n",
    "python-name": b"classes: !!python/name:os.system\n",
}


@pytest.mark.parametrize("name", list(TAXONOMIES))
def test_a_hostile_taxonomy_is_named_and_one_clear_error(root: Path, name: str) -> None:
    (root / "taxonomy.yaml").write_bytes(TAXONOMIES[name])
    assert faults(root) == [("taxonomy-corrupt", "taxonomy.yaml")]
    fragment = "not UTF-8" if name == "not-utf8" else "python"
    one_error(run_cli("labels", "taxonomy", "--store", str(root)), fragment)
    one_error(run_cli("label", "--store", str(root), "--port", "0"), "taxonomy.yaml")


def test_a_taxonomy_linked_to_a_fifo_is_refused_not_waited_on(root: Path) -> None:
    fifo = root.parent / "fifo"
    os.mkfifo(fifo)
    (root / "taxonomy.yaml").symlink_to(fifo)
    assert faults(root) == [("taxonomy-corrupt", "taxonomy.yaml")]
    one_error(run_cli("labels", "taxonomy", "--store", str(root)), "taxonomy.yaml")


def test_junk_under_ui_claims_is_named_and_never_followed(root: Path) -> None:
    book = ClaimBook(root)
    assert book.take("seg-a", "server/page", "ann") is not None
    folder = root / "ui" / "claims"
    (folder / "junk.json").write_text("{not json")
    (folder / "seg-b.json").write_text(json.dumps({"segment_id": "seg-c", "holder": "x"}))
    (folder / "notes.txt").write_bytes(b"\xff\xfe")
    (folder / "seg-d.json").symlink_to("/proc/self/status")
    os.mkfifo(folder / "seg-e.json")
    (folder / "sub").mkdir()
    found = sorted(faults(root))
    assert found == [
        ("claims-corrupt", name)
        for name in ["junk.json", "notes.txt", "seg-b.json", "seg-d.json", "seg-e.json", "sub"]
    ]
    assert set(book.others("someone else")) == {"seg-a"}  # junk, links and FIFOs are no claims
    with pytest.raises(ValueError, match="cannot name a claim file"):
        book.take("../../escape", "server/page", "ann")
    assert not (root / "ui" / "escape.json").exists()


def forged_run(store: Store, run_id: str, model_sha: str, classes: list[str]) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "created_at": datetime.now(UTC),
        "dataset": "w@1",
        "dataset_sha256": "0" * 64,
        "pipeline": "alof-adaboost",
        "params": "{}",
        "seed": 0,
        "split": "forged",
        "classes": classes,
        "metrics": json.dumps({"accuracy": 1.0, "macro_f1": 1.0}),
        "fold_metrics": "[]",
        "fit_seconds": 0.0,
        "model_sha256": model_sha,
        "predictions_sha256": model_sha,
        "terrainlog_version": "forged",
    }


def test_models_promote_refuses_forged_runs(
    root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import skops.io as sio

    store = Store.open(root)
    log = store.logs_table().to_pylist()[0]
    not_a_pipeline = tmp_path / "dict.skops"
    not_a_pipeline.write_bytes(sio.dumps({"classes_": [0, 1]}))
    garbage = tmp_path / "garbage.skops"
    garbage.write_bytes(b"PK\x03\x04 not really a zip")
    runs = {
        "forged-missing": hashlib.sha256(b"nothing").hexdigest(),
        "forged-a-log": log["object_sha256"],
        "forged-path": "../../../../etc/passwd",
    }
    with store.staging() as staging, store.transaction("forged runs") as tx:
        for name, path in (("forged-dict", not_a_pipeline), ("forged-garbage", garbage)):
            staged = staging / path.name
            shutil.copy(path, staged)
            runs[name] = tx.place_object(staged)
        tx.append(
            store.runs,
            [forged_run(store, run, sha, ["ice", "snow"]) for run, sha in runs.items()],
        )
    from terrainlog.cli import main

    create = ["--create"] if "--create" in run_cli("models", "promote", "--help").stdout else []
    capsys.readouterr()
    for run in runs:
        assert main(["models", "promote", "terrain", run, *create, "--store", str(root)]) == 1
        out, err = capsys.readouterr()
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("terrainlog: error: "), (run, err)
        assert "is current" not in out
    assert not (root / "tables" / "model_events").exists()
