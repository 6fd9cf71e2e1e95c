"""Simulated logs carry their terrain as per-sample source labels (the bag's /terrain topic).

The issue's command chain runs through the real CLI in a shell (no Python of ours between the
steps), and what it stored is checked against the simulator's truth files: every sample's
source label, every contact segment's label and purity. Real bags (rosbags' writer), a real
store.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from terrainlog.cli import main
from terrainlog.normalized import NormalizedLog
from terrainlog.simulate import load_truth, simulate
from terrainlog.store import Store

DURATION_S = 20


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The issue's chain, 20 s instead of 60, in one shell: simulate && ingest && dataset."""
    work = tmp_path_factory.mktemp("chain")
    tl = f"{shlex.quote(sys.executable)} -m terrainlog"
    bag = f"OUT/sim-hexapod-{DURATION_S}s-seed1"
    script = (
        f"{tl} simulate OUT --robot hexapod --duration {DURATION_S} --seed 1"
        f" && {tl} ingest {bag} --profile sim-hexapod --store S --no-progress"
        # no --folds: one log is one run, which gets one fold and a note saying so
        f" && {tl} dataset create c --segments contact --filter param.rule==force_threshold"
        " --length 69 --store S"
    )
    done = subprocess.run(
        ["bash", "-c", script], check=False, cwd=work, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return work, done.stdout


def test_the_chain_gives_labelled_contact_segments(chain: tuple[Path, str]) -> None:
    work, out = chain
    created = [line for line in out.splitlines() if line.startswith("created c@1")]
    assert created, out
    assert "0 unlabelled left out" in created[0] and "1 group in 1 fold" in created[0]
    assert "note: 1 fold: --split run gives one run; `terrainlog train` needs at least two " in out
    count = int(created[0].split(": ")[1].split()[0])
    segments = Store.open(work / "S").segments_table().to_pandas()
    force = segments[(segments.kind == "contact") & segments.params.str.contains("force_thr")]
    assert count == len(force) > 50  # every force-threshold stance, none left out
    assert force.label.notna().all()
    assert ((force.purity > 0.5) & (force.purity <= 1.0)).all()


def test_source_labels_are_the_truth_at_every_sample(chain: tuple[Path, str]) -> None:
    work, _ = chain
    truth = load_truth(work / "OUT" / f"sim-hexapod-{DURATION_S}s-seed1")
    store = Store.open(work / "S")
    (row,) = store.logs_table().to_pylist()
    with NormalizedLog(store.objects.path_of(row["object_sha256"])) as log:
        assert "source_label" in log.channels
        names = json.loads(log.metadata["terrainlog"]["label_names"])["source_label"]
        labels = log.read("source_label")
        assert labels.valid.all()
        codes = labels.values[0].astype(int)
    stored = np.asarray(names)[codes]
    assert stored.tolist() == truth.terrain.tolist()
    assert len(set(stored)) >= 2  # the walk crosses a terrain boundary
    # Each contact segment: the majority terrain of its samples, and the share that has it.
    segments = store.segments_table().to_pandas()
    contacts = segments[segments.kind == "contact"]
    assert len(contacts) > 100
    mixed = 0
    for seg in contacts.itertuples():
        part = truth.terrain[seg.start_index : seg.end_index]
        label, n = Counter(part.tolist()).most_common(1)[0]
        assert seg.label == label
        assert seg.purity == pytest.approx(n / len(part))
        mixed += n < len(part)
    assert mixed >= 1  # a stance across the boundary is impure


def test_without_source_labels_the_bag_has_no_terrain_topic(tmp_path: Path) -> None:
    log = simulate(tmp_path, duration_s=3.0, seed=2, source_labels=False)
    assert "/terrain" not in log.messages and not log.source_labels
    argv = ["simulate", str(tmp_path), "--duration", "3", "--seed", "2", "--no-source-labels"]
    assert main([*argv, "--robot", "quadruped"]) == 0
    quadruped = tmp_path / "sim-quadruped-3s-seed2"
    for bag in (log.bag, quadruped):
        with AnyReader([bag]) as reader:
            assert "/terrain" not in {c.topic for c in reader.connections}
    store = tmp_path / "store"
    argv = ["ingest", str(log.bag), "--profile", log.profile, "--store", str(store)]
    assert main([*argv, "--no-progress", "--jobs", "1"]) == 0
    segments = Store.open(store).segments_table().to_pandas()
    assert len(segments) and segments.label.isna().all()


def test_the_quadruped_profile_maps_the_labels_too(tmp_path: Path) -> None:
    log = simulate(tmp_path, robot="quadruped", duration_s=3.0, seed=4, terrains=["grass"])
    store = tmp_path / "store"
    argv = ["ingest", str(log.bag), "--profile", "sim-quadruped", "--store", str(store)]
    assert main([*argv, "--no-progress", "--jobs", "1"]) == 0
    segments = Store.open(store).segments_table().to_pandas()
    assert set(segments.label) == {"grass"} and (segments.purity == 1.0).all()


def test_string_labels_of_any_bag_become_codes(tmp_path: Path) -> None:
    """The bag reader's categorical path on a hand-written bag: case folded as the profile's
    terrain.case says, empty text unlabelled."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    string, vector = store.types["std_msgs/msg/String"], "geometry_msgs/msg/Vector3Stamped"
    header, stamp = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    vec = store.types["geometry_msgs/msg/Vector3"]
    bag = tmp_path / "bag"
    texts = ["Grass"] * 40 + [""] * 20 + ["mud"] * 40
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        labels = writer.add_connection("/label", "std_msgs/msg/String", typestore=store)
        accel = writer.add_connection("/accel", vector, typestore=store)
        for i, text in enumerate(texts):
            t = 1_000_000_000 + i * 10_000_000
            msg = store.types[vector](
                header(stamp(t // 10**9, t % 10**9), "a"), vec(0.0, 0.0, 9.81)
            )
            writer.write(accel, t, store.serialize_cdr(msg, vector))
            writer.write(labels, t, store.serialize_cdr(string(data=text), "std_msgs/msg/String"))
    profile = {
        "name": "labelled-bag",
        "robot": "test",
        "format": "bag",
        "rate_hz": 100,
        "channels": {
            "leg_accel": {
                "from": {"topic": "/accel"},
                "fields": {f"a.{x}": {"path": f"vector.{x}", "unit": "m/s^2"} for x in "xyz"},
            },
            "source_label": {
                "from": {"topic": "/label"},
                "fields": {"terrain": {"path": "data", "unit": "code"}},
            },
        },
        "segments": [{"kind": "window", "length_s": 0.2, "stride_s": 0.2}],
    }
    path = tmp_path / "labelled.yaml"
    path.write_text(yaml.safe_dump(profile))
    root = tmp_path / "store"
    argv = ["ingest", str(bag), "--profile", str(path), "--store", str(root)]
    assert main([*argv, "--no-progress", "--jobs", "1"]) == 0
    windows = Store.open(root).segments_table().to_pandas().sort_values("start_index")
    labels = [x if isinstance(x, str) else None for x in windows.label]
    assert labels == ["grass", "grass", None, "mud", "mud"]
