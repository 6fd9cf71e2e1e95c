"""`terrainlog export foxglove`: per-sample topics for every channel, segments, the clock.

Real files throughout: the bundled BorealTC sample and a simulated hexapod bag ingested into
a real store, exported through the CLI, and read back with rosbags' AnyReader (which opens a
plain MCAP file) and with mcap's reader (CRCs validated). No Foxglove app runs here: the
layout file is checked against the exported topics and fields only.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import REPO, SAMPLE, ingest_cli
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from terrainlog.cli import main
from terrainlog.export.foxglove import META_EXPORT
from terrainlog.simulate import simulate
from terrainlog.store import Store, hash_file

LAYOUT = REPO / "docs" / "foxglove" / "terrainlog-layout.json"
LOGS = ("ASPHALT/02", "MIXED/00", "sim-hexapod-6s-seed5")


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    work = tmp_path_factory.mktemp("foxglove")
    root = work / "store"
    args = [str(SAMPLE / "ASPHALT"), str(SAMPLE / "MIXED"), "--store", str(root)]
    assert ingest_cli(*args, "--profile", "husky-borealtc") == 0
    sim = simulate(work / "sim", duration_s=6.0, seed=5, patch_m=0.5)
    assert ingest_cli(str(sim.bag), "--profile", "sim-hexapod", "--store", str(root)) == 0
    files = {}
    for name in LOGS:
        out = work / f"{name.replace('/', '-')}.mcap"
        assert main(["export", "foxglove", name, "-o", str(out), "--store", str(root)]) == 0
        files[name] = out
    return root, files


def stored(root: Path, name: str) -> Any:
    store = Store.open(root)
    (row,) = [r for r in store.logs_table().to_pylist() if r["name"] == name]
    return store, row


def export_meta(path: Path) -> dict[str, str]:
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == META_EXPORT:
                return dict(record.metadata)
    raise AssertionError(f"{path}: no {META_EXPORT} metadata")


def get(msg: Any, path: str) -> Any:
    for part in path.split("."):
        msg = getattr(msg, part)
    return msg


def read_back(path: Path, topics: set[str] | None = None) -> dict[str, list[tuple[int, Any]]]:
    """The file's messages (of `topics`, or all) decoded by rosbags: (log time, message)."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t, raw in reader.messages(conns):
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


@pytest.mark.parametrize("name", ["ASPHALT/02", "sim-hexapod-6s-seed5"])
def test_rosbags_reads_every_channel_back_sample_by_sample(
    exported: tuple[Path, dict[str, Path]], name: str
) -> None:
    root, files = exported
    fields = json.loads(export_meta(files[name])["fields"])
    messages = read_back(files[name])
    store, row = stored(root, name)
    with store.open_log(row) as log:
        assert set(fields) == set(log.channels)
        times = log.times_ns().tolist()
        for channel, samples in log.read_all().items():
            got = messages[f"/terrainlog/{channel}"]
            assert [t for t, _ in got] == times  # one message per clock sample, in order
            stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got]
            assert stamps == times
            assert [bool(m.valid) for _, m in got] == samples.valid.tolist()
            if channel == "source_label":
                names = json.loads(log.metadata["terrainlog"]["label_names"])[channel]
                codes = samples.values[0].astype(int).tolist()
                assert [m.terrain for _, m in got] == [names[c] for c in codes]
                continue
            for i, canonical in enumerate(samples.fields):
                path = fields[channel][canonical]
                values = np.array([get(m, path) for _, m in got], dtype=np.float64)
                np.testing.assert_array_equal(values, samples.values[i])  # NaN where invalid
    assert sum(len(v) for v in messages.values()) > len(times) * len(fields)


def test_mcap_reader_validates_every_crc_and_the_summary_counts(
    exported: tuple[Path, dict[str, Path]],
) -> None:
    root, files = exported
    for name, path in files.items():
        store, row = stored(root, name)
        with store.open_log(row) as log:
            count = log.sample_count
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            assert reader.get_header().profile == "ros2"
            assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
            assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
            by_index = {
                summary.channels[k].topic: n
                for k, n in summary.statistics.channel_message_counts.items()
            }
            if name == "MIXED/00":  # 350,000 messages: read back by rosbags elsewhere
                seen = Counter(by_index)
            else:
                seen = Counter(ch.topic for _s, ch, _m in reader.iter_messages())
        assert by_index == dict(seen)
        samples = {t: n for t, n in seen.items() if t.count("/") == 2 and "segments" not in t}
        assert set(samples.values()) == {count}
        segments = Store.open(root).segments_table().to_pandas()
        mine = int((segments.log_id == row["log_id"]).sum())
        assert seen["/terrainlog/segments"] == seen["/terrainlog/segments/detail"] == mine > 0


def test_segments_are_log_messages_with_their_labels(
    exported: tuple[Path, dict[str, Path]],
) -> None:
    root, files = exported
    wanted = {"/terrainlog/segments", "/terrainlog/segments/detail", "/terrainlog/source_label"}
    messages = read_back(files["MIXED/00"], wanted)
    segments = Store.open(root).segments_table().to_pandas()
    _store, row = stored(root, "MIXED/00")
    mine = segments[segments.log_id == row["log_id"]].set_index("segment_id")
    logs = messages["/terrainlog/segments"]
    details = messages["/terrainlog/segments/detail"]
    assert [t for t, _ in logs] == sorted(t for t, _ in logs)
    assert {m.segment_id for _, m in details} == set(mine.index)
    for (t, log_msg), (_, seg) in zip(logs, details, strict=True):
        truth = mine.loc[seg.segment_id]
        assert t == truth.start_ns == seg.start_ns
        assert log_msg.name == f"{truth.kind}/{truth.member or '-'}"
        assert seg.segment_id in log_msg.msg
        if isinstance(truth.label, str):
            assert f"source label {truth.label} (purity {truth.purity:.2f})" in log_msg.msg
        else:
            assert "no source label" in log_msg.msg
    # MIXED's per-row labels, unlabelled rows included, as text per sample
    terrains = Counter(m.terrain for _, m in messages["/terrainlog/source_label"])
    assert len(terrains) >= 3 and "" in terrains


def test_the_clock_is_the_source_clock_or_counts_from_the_epoch(
    exported: tuple[Path, dict[str, Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, files = exported
    assert export_meta(files["sim-hexapod-6s-seed5"])["clock"] == "source"
    relative = export_meta(files["ASPHALT/02"])
    assert relative["clock"] == "relative" and relative["start_ns"] == "0"
    out = tmp_path / "moved.mcap"
    argv = ["export", "foxglove", "ASPHALT/02", "-o", str(out), "--store", str(root)]
    assert main([*argv, "--start", "2023-05-04T10:00:00Z", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["clock"] == "given" and doc["start_ns"] == 1_683_194_400 * 10**9
    first = next(iter(read_back(out)["/terrainlog/imu"]))
    assert first[0] == doc["start_ns"]
    assert first[1].header.stamp.sec == 1_683_194_400
    assert main([*argv, "--force"]) == 0
    assert "has no absolute clock" in capsys.readouterr().err


def test_bad_requests_fail_in_one_line_and_leave_files_alone(
    exported: tuple[Path, dict[str, Path]], capsys: pytest.CaptureFixture[str]
) -> None:
    root, files = exported
    store, row = stored(root, "ASPHALT/02")
    sha = hash_file(store.log_object(row))
    target = files["ASPHALT/02"]
    before = target.read_bytes()
    base = ["export", "foxglove", "ASPHALT/02", "--store", str(root)]
    cases = [
        ([*base, "-o", str(target)], "exists already"),
        (
            [*base, "-o", str(target), "--force", "--channels", "imu,taxels"],
            "log ASPHALT/02: no channel taxels; it has ",  # the log as named, not its object
        ),
        ([*base, "-o", str(target), "--force", "--start", "yesterday"], "ISO 8601"),
        (["export", "foxglove", "NOPE", "-o", "x.mcap", "--store", str(root)], "NOPE"),
    ]
    for argv, problem in cases:
        assert main(argv) == 1
        err = capsys.readouterr().err.strip()
        assert err.startswith("terrainlog: error: ") and problem in err and "\n" not in err
    assert target.read_bytes() == before
    assert not list(target.parent.glob(".*.part"))
    assert hash_file(store.log_object(row)) == sha  # the stored object is never touched


def test_the_layout_names_its_panels_and_topics_the_exports_have(
    exported: tuple[Path, dict[str, Path]],
) -> None:
    _root, files = exported
    layout = json.loads(LAYOUT.read_text())
    panels = {key.split("!")[0] for key in layout["configById"]}
    assert panels == {"Plot", "StateTransitions", "RosOut", "RawMessages", "map"}

    def leaves(node: Any) -> list[str]:
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    firsts: dict[str, Any] = {}
    for path in (files["ASPHALT/02"], files["sim-hexapod-6s-seed5"]):  # wheels; legs, DGPS
        for topic, got in read_back(path).items():
            firsts.setdefault(topic, got[0][1])
    wanted = []
    for config in layout["configById"].values():
        wanted += [p["value"] for p in config.get("paths", [])]
        wanted += [config[k] for k in ("topicPath", "topicToRender", "followTopic") if k in config]
    assert len(wanted) > 10
    for value in wanted:
        topic, _, field = value.partition(".")
        assert topic in firsts, value
        if field:
            get(firsts[topic], field)  # raises AttributeError for a field the topic lacks


def test_foxglove_s_own_ros2_decoder_reads_every_message(
    exported: tuple[Path, dict[str, Path]],
) -> None:
    """mcap-ros2-support, the ros2msg parser and CDR decoder of the MCAP project, a second
    reading independent of rosbags (run where it is installed)."""
    decoder = pytest.importorskip("mcap_ros2.decoder")
    _root, files = exported
    path = files["sim-hexapod-6s-seed5"]
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        got = Counter(ch.topic for _s, ch, _m, _d in reader.iter_decoded_messages())
    assert got == Counter({t: len(v) for t, v in read_back(path).items()})


def test_field_names_any_robot_uses_become_paths_that_decode() -> None:
    """Joint names with capitals, dashes or a leading digit, a field that is also a prefix of
    another, fields named like the header: unique lower-case paths, each value at its own."""
    import re

    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from terrainlog.export.foxglove import _ChannelType, ros2msg_text

    names = ["FL_hip-Joint.position", "2nd.velocity", "a", "a.b", "header", "valid", "x__y."]
    store = get_typestore(Stores.ROS2_HUMBLE)
    typ = _ChannelType(store, "joints", names)
    assert len(set(typ.paths)) == len(names)
    for path in typ.paths:
        assert all(re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)*", p) for p in path.split(".")), path
    assert typ.paths[0] == "fl_hip_joint.position"
    text = ros2msg_text(store, typ.msgtype)
    fresh = get_typestore(Stores.EMPTY)
    fresh.register(get_types_from_msg(text, typ.msgtype))  # the schema alone defines it
    values = np.arange(2 * len(names), dtype=np.float64).reshape(len(names), 2)
    stamps = np.array([5_000_000_001, 5_010_000_001], dtype=np.int64)
    datas = typ.encode(stamps, values, np.array([1, 0], dtype=np.uint8))
    for k, data in enumerate(datas):
        msg = fresh.deserialize_cdr(data, typ.msgtype)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 10_000_000 * k + 1)
        assert msg.valid is (k == 0)
        assert [get(msg, p) for p in typ.paths] == values[:, k].tolist()
