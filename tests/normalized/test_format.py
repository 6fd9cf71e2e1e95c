"""Normalised MCAP: CRC-validated reads, rosbags decoding from the embedded schema, metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ingest_cli, read_store_logs
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from terrainlog.channels import SAMPLE_BLOCK_TYPE, schema_text
from terrainlog.errors import SourceError
from terrainlog.normalized import NormalizedLog
from terrainlog.profiles import builtin_profiles
from terrainlog.store import Store, hash_file


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("fmt") / "store"
    assert (
        ingest_cli(
            str(SAMPLE / "ICE"),
            str(SAMPLE / "MIXED"),
            "--profile",
            "husky-borealtc",
            "--store",
            str(root),
            "--viewer-topics",
        )
        == 0
    )
    return root


def objects(store: Path) -> dict[str, Path]:
    s = Store.open(store)
    return {r["name"]: s.objects.path_of(r["object_sha256"]) for r in read_store_logs(store)}


def test_every_message_reads_with_crcs_and_decodes_with_rosbags(store: Path) -> None:
    for path in objects(store).values():
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            assert summary is not None
            schema = next(s for s in summary.schemas.values() if s.name == SAMPLE_BLOCK_TYPE)
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == schema_text(SAMPLE_BLOCK_TYPE)  # schemas/ embedded
            typestore = get_typestore(Stores.EMPTY)
            typestore.register(get_types_from_msg(schema.data.decode(), SAMPLE_BLOCK_TYPE))
            blocks = 0
            for sch, channel, message in reader.iter_messages(
                topics=[
                    c.topic
                    for c in summary.channels.values()
                    if c.topic.startswith("/terrainlog/") and c.topic != "/terrainlog/segments"
                ]
            ):
                assert sch is not None and sch.name == SAMPLE_BLOCK_TYPE
                block = typestore.deserialize_cdr(message.data, SAMPLE_BLOCK_TYPE)
                assert block.values.shape == (len(block.fields) * block.sample_count,)
                assert block.valid.shape == (block.sample_count,)
                assert message.log_time == block.clock_start_ns + round(
                    block.first_index * 1e9 / block.rate_hz
                )
                assert json.loads(channel.metadata["fields"]) == list(block.fields)
                blocks += 1
            assert blocks > 0


def test_metadata_records_carry_profile_source_and_resampling(store: Path) -> None:
    profile_text = builtin_profiles()["husky-borealtc"].read_text()
    row = next(r for r in read_store_logs(store) if r["name"] == "ICE/11")
    with NormalizedLog(objects(store)["ICE/11"]) as log:
        meta = log.metadata
        assert meta["terrainlog"]["profile"] == "husky-borealtc"
        assert meta["terrainlog"]["terrainlog_version"]
        assert meta["terrainlog"]["log_id"] == row["log_id"]
        assert meta["terrainlog.source"]["sha256"] == row["source_sha256"]
        files = json.loads(meta["terrainlog.source"]["files"])
        assert [f["path"] for f in files] == ["imu_11.csv", "pro_11.csv"]
        assert [f["sha256"] for f in files] == [f["sha256"] for f in row["source_files"]]
        info = log.resample_info()
        assert info["rate_hz"] == 100.0
        assert info["method"] == {"imu": "linear", "wheels": "linear", "travel": "derived"}
        assert info["max_gap_s"]["wheels"] == pytest.approx(5 * 0.1538, rel=0.01)
        assert log.profile_text == profile_text  # the profile travels with the file
        assert "channels.yaml" in log.attachments


def test_object_names_are_the_sha256_of_their_bytes(store: Path) -> None:
    s = Store.open(store)
    for row in read_store_logs(store):
        path = s.objects.path_of(row["object_sha256"])
        assert hash_file(path) == (row["object_sha256"], row["object_bytes"])
        for f in row["source_files"]:
            assert hash_file(s.objects.path_of(f["sha256"]))[0] == f["sha256"]


def test_windowed_reads_equal_slices_of_the_whole(store: Path) -> None:
    with NormalizedLog(objects(store)["MIXED/00"]) as log:
        whole = log.read("wheels")
        for start, stop in [(0, 1), (99, 101), (12_345, 15_000), (log.sample_count - 7, None)]:
            part = log.read("wheels", ["right.current"], start, stop)
            end = log.sample_count if stop is None else stop
            np.testing.assert_array_equal(part.values[0], whole.values[1, start:end])
            np.testing.assert_array_equal(part.valid, whole.valid[start:end])
        with pytest.raises(KeyError, match="no channel 'imu'; it holds: wheels, source_label"):
            log.read("imu")
        with pytest.raises(KeyError, match="has no field 'left.torque'"):
            log.read("wheels", ["left.torque"])


def test_viewer_topics_hold_one_standard_imu_message_per_valid_sample(store: Path) -> None:
    path = objects(store)["ICE/11"]
    with NormalizedLog(path) as log:
        imu = log.read("imu")
        times = log.times_ns()[imu.valid]
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        typestore = get_typestore(Stores.ROS2_HUMBLE)
        stamps, az = [], []
        for _s, _c, m in reader.iter_messages(topics=["/viewer/imu"]):
            msg = typestore.deserialize_cdr(m.data, "sensor_msgs/msg/Imu")
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            az.append(msg.linear_acceleration.z)
    np.testing.assert_array_equal(stamps, times)
    z = imu.fields.index("linear_acceleration.z")
    np.testing.assert_allclose(az, imu.values[z][imu.valid], atol=0)


def test_a_damaged_normalised_file_is_refused(store: Path, tmp_path: Path) -> None:
    src = objects(store)["ICE/11"]
    bad = tmp_path / "bad.mcap"
    data = bytearray(src.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = b"\x00" * 64
    bad.write_bytes(bytes(data))
    with pytest.raises(SourceError, match=rf"{bad}: normalised MCAP is damaged"):
        with NormalizedLog(bad) as log:
            log.read("imu")
