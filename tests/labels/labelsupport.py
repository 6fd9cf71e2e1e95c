"""Helpers of the label tests: a copy of an ingested sample store, the `labels` command."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import pytest
from conftest import SAMPLE, ingest_cli

from terrainlog.labels.cli import add_commands, run
from terrainlog.store import Store


def sample_store(factory: pytest.TempPathFactory, tmp: Path) -> Path:
    """A fresh copy of the BorealTC sample ingested once per session (source labels in)."""
    template = factory.getbasetemp() / "labels-sample-store"
    if not template.exists():
        building = factory.mktemp("building") / "store"
        code = ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(building))
        assert code == 0
        building.rename(template)
    root = tmp / "store"
    shutil.copytree(template, root)
    return root


def segment_ids(root: Path, kind: str = "window") -> list[str]:
    rows = Store.open(root).segments_table().to_pylist()
    return sorted(r["segment_id"] for r in rows if r["kind"] == kind)


def _store_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--store", type=Path, required=True)


def labels(*argv: str) -> int:
    """`terrainlog labels ARGV...` through the command group, as terrainlog's main wires it."""
    parser = argparse.ArgumentParser(prog="terrainlog")
    add_commands(parser.add_subparsers(dest="command", required=True), _store_arg)
    return run(parser.parse_args(["labels", *argv]))
