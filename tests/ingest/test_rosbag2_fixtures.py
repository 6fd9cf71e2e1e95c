"""Real rosbag2 test bags (ros2/rosbag2, Apache-2.0; see tests/data/rosbag2/SOURCE.md).

They hold std_msgs and test_msgs topics, not sensor data: the tests map test_msgs fields onto
canonical channels with profiles written here, and check the values against the bag's own,
read independently with rosbags.
"""

from __future__ import annotations

import re
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from bags import listing, storage_file, strip_definitions
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from terrainlog.errors import ProfileError
from terrainlog.ingest import LogOutcome, discover, ingest
from terrainlog.ingest.readers.bag import _open_rosbags
from terrainlog.normalized import NormalizedLog
from terrainlog.profiles import load_profile
from terrainlog.store import Store

DATA = Path(__file__).resolve().parents[1] / "data" / "rosbag2"
CDR_TEST = {"sqlite3": DATA / "sqlite3_cdr_test", "mcap": DATA / "mcap_cdr_test"}
WBAG = DATA / "wbag"
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "rosbag2"
ORIGINALS = {
    "sqlite3_cdr_test": "rosbag2_tests/resources/sqlite3/cdr_test",
    "mcap_cdr_test": "rosbag2_tests/resources/mcap/cdr_test",
    "wbag": "rosbag2_py/test/resources/mcap/wbag",
}

# canonical field -> (topic, field path in the test_msgs message)
MAPPING = {
    "imu": {
        "linear_acceleration.x": ("/test_topic", "float64_value"),
        "linear_acceleration.y": ("/test_topic", "int32_value"),
        "linear_acceleration.z": ("/test_topic", "uint8_value"),
    },
    "odometry": {
        "position.x": ("/array_topic", "float64_values_default[0]"),
        "position.y": ("/array_topic", "float64_values_default[2]"),
        "position.z": ("/array_topic", "bool_values[0]"),
        "linear_velocity.x": ("/array_topic", "int32_values_default[1]"),
        "linear_velocity.y": ("/array_topic", "basic_types_values[1].int32_value"),
    },
}
TYPES = {"/test_topic": "test_msgs/msg/BasicTypes", "/array_topic": "test_msgs/msg/Arrays"}


def cdr_profile(types: dict[str, str] | None = None) -> dict[str, Any]:
    channels = {
        name: {
            "required": True,
            "from": {"topic": next(iter(fields.values()))[0]},
            "fields": {f: {"path": path} for f, (_topic, path) in fields.items()},
        }
        for name, fields in MAPPING.items()
    }
    profile: dict[str, Any] = {
        "name": "rosbag2-cdr-test",
        "format": "bag",
        "rate_hz": 100,
        "checks": {"gravity": False},
        "channels": channels,
    }
    if types:
        profile["types"] = types
    return profile


def write_test_profile(tmp_path: Path, types: dict[str, str] | None = None) -> str:
    path = tmp_path / "cdr-test.yaml"
    path.write_text(yaml.safe_dump(cdr_profile(types), sort_keys=False))
    return str(path)


@pytest.fixture
def store(tmp_path: Path) -> Store:
    return Store.open(tmp_path / "store", create=True)


def run(store: Store, path: Path, profile: str) -> LogOutcome:
    prof = load_profile(profile)
    (outcome,) = ingest(store, discover([path], prof), prof)
    return outcome


def read_truth(bag: Path) -> dict[str, tuple[np.ndarray, list[Any]]]:
    """topic -> (log times in ns, messages), straight from rosbags."""
    out: dict[str, tuple[list[int], list[Any]]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, t, raw in reader.messages():
            times, msgs = out.setdefault(conn.topic, ([], []))
            times.append(t)
            msgs.append(reader.deserialize(raw, conn.msgtype))
    return {k: (np.asarray(t, dtype=np.int64), m) for k, (t, m) in out.items()}


def value_at(msg: Any, path: str) -> float:
    obj = msg
    for token in path.split("."):
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", token)
        assert m is not None
        obj = getattr(obj, m[1])
        if m[2] is not None:
            obj = obj[int(m[2])]
    return float(obj)


def assert_equals_bag(store: Store, outcome: LogOutcome, bag: Path) -> None:
    assert outcome.status == "ingested", outcome.error
    truth = read_truth(bag)
    (row,) = [r for r in store.logs_table().to_pylist() if r["log_id"] == outcome.log_id]
    with NormalizedLog(store.objects.path_of(row["object_sha256"])) as log:
        first = min(int(t[0]) for t, _ in truth.values())
        assert log.clock_start_ns == first  # no header: the log times
        clock = log.times_ns()
        for channel, fields in MAPPING.items():
            samples = log.read(channel, list(fields))
            assert samples.valid.sum() > 10
            for i, (field, (topic, path)) in enumerate(fields.items()):
                times, msgs = truth[topic]
                source = np.array([value_at(m, path) for m in msgs])
                # values between the bag's messages are interpolated from the bag's values
                rel = (times - first).astype(np.float64)
                want = np.interp((clock - first).astype(np.float64), rel, source)
                got = samples.values[i][samples.valid]
                np.testing.assert_allclose(
                    got, want[samples.valid], rtol=1e-14, atol=1e-12, err_msg=field
                )


# --- the copies --------------------------------------------------------------------------------


def test_copies_keep_their_licence_note() -> None:
    assert "Apache" in (DATA / "SOURCE.md").read_text()
    assert "Apache License" in (DATA / "LICENSE_head.txt").read_text()


def test_copies_equal_the_shared_originals() -> None:
    if not SHARED.is_dir():
        pytest.skip("../shared/data/rosbag2 is not present")
    for copy, original in ORIGINALS.items():
        for path in sorted((SHARED / original).iterdir()):
            assert (DATA / copy / path.name).read_bytes() == path.read_bytes()


# --- cdr_test: sqlite3 and mcap storage ------------------------------------------------------


@pytest.mark.parametrize("storage", list(CDR_TEST))
def test_cdr_test_bag_defines_its_types(storage: str) -> None:
    assert "test_msgs/msg/BasicTypes" not in get_typestore(Stores.ROS2_HUMBLE).types
    with AnyReader([CDR_TEST[storage]]) as reader:  # no default typestore: the bag's own
        assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == {
            "/test_topic": ("test_msgs/msg/BasicTypes", 3),
            "/array_topic": ("test_msgs/msg/Arrays", 4),
        }
        assert set(TYPES.values()) <= set(reader.typestore.types)


@pytest.mark.parametrize("storage", list(CDR_TEST))
def test_cdr_test_ingests_with_the_bags_values(tmp_path: Path, store: Store, storage: str) -> None:
    bag = CDR_TEST[storage]
    (log,) = discover([bag], load_profile("ros2-generic"))
    assert (log.kind, log.path, [p.name for p in log.files()]) == (
        "rosbag2",
        bag,
        ["metadata.yaml", storage_file(bag).name],
    )
    outcome = run(store, bag, write_test_profile(tmp_path))
    assert outcome.channels == ["imu", "odometry"]
    assert outcome.source_samples == 3 + 4
    assert_equals_bag(store, outcome, bag)


@pytest.mark.parametrize("storage", list(CDR_TEST))
def test_no_matching_topic_names_the_bag_and_its_topics(store: Store, storage: str) -> None:
    bag = CDR_TEST[storage]
    before = listing(store.root)
    outcome = run(store, bag, "ros2-generic")
    assert outcome.status == "failed"
    error = outcome.error or ""
    assert error.startswith(f"{bag}: no topic matches any channel of profile ros2-generic")
    assert "/test_topic (test_msgs/msg/BasicTypes, 3 messages)" in error
    assert "/array_topic (test_msgs/msg/Arrays, 4 messages)" in error
    assert listing(store.root) == before


# --- a bag that does not define its types ----------------------------------------------------


def definitions(db3: Path) -> dict[str, str]:
    """Every type defined in a sqlite3 bag, one .msg text each, split at its MSG: sections."""
    with sqlite3.connect(f"file:{db3}?mode=ro", uri=True) as db:
        rows = db.execute("SELECT topic_type, encoded_message_definition FROM message_definitions")
        texts = list(rows)
    db.close()
    out: dict[str, str] = {}
    for name, text in texts:
        parts = re.split(r"^=+\nMSG: (\S+)\n", text, flags=re.MULTILINE)
        out[name] = parts[0]
        for dep, body in zip(parts[1::2], parts[2::2], strict=True):
            pkg, typ = dep.split("/")
            out.setdefault(f"{pkg}/msg/{typ}", body)
    return out


@pytest.fixture
def undefined(tmp_path: Path) -> Path:
    """The sqlite3 cdr_test bag without its message definitions, as bags before ROS 2 Iron."""
    bag = tmp_path / "undefined"
    shutil.copytree(CDR_TEST["sqlite3"], bag)
    for p in bag.iterdir():
        p.chmod(0o644)
    strip_definitions(storage_file(bag))
    return bag


def test_types_missing_from_the_bag(tmp_path: Path, store: Store, undefined: Path) -> None:
    with pytest.raises(AnyReaderError, match="no type definitions"), AnyReader([undefined]):
        pass
    before = listing(store.root)
    outcome = run(store, undefined, write_test_profile(tmp_path))
    assert outcome.status == "failed"
    error = outcome.error or ""
    assert error.startswith(f"{undefined}: ")
    assert re.search(r"topic /(test|array)_topic has message type test_msgs/msg/\w+", error)
    assert "add its definition" in error
    assert "types:" in error
    assert listing(store.root) == before


def test_profile_types_make_it_ingest(tmp_path: Path, store: Store, undefined: Path) -> None:
    types = definitions(storage_file(CDR_TEST["sqlite3"]))
    # Arrays refers to BasicTypes, Constants and Defaults: each is its own entry of types:
    assert {"test_msgs/msg/Constants", "test_msgs/msg/Defaults"} <= set(types)
    assert "MSG:" not in types["test_msgs/msg/Arrays"]
    outcome = run(store, undefined, write_test_profile(tmp_path, types))
    assert_equals_bag(store, outcome, CDR_TEST["sqlite3"])


def test_a_bad_definition_in_the_profile_names_it(
    tmp_path: Path, store: Store, undefined: Path
) -> None:
    types = {"test_msgs/msg/BasicTypes": "float64 float64_value\nint32[ broken\n"}
    path = write_test_profile(tmp_path, types)
    with pytest.raises(ProfileError, match="types.test_msgs/msg/BasicTypes: not a valid message"):
        load_profile(path)  # refused when the profile is loaded, before any log is read


# --- wbag: one bag split into five files ------------------------------------------------------


def test_split_bag_is_counted_whole(store: Store) -> None:
    meta = yaml.safe_load((WBAG / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert sum(counts.values()) == meta["message_count"] == 6074
    profile = load_profile("ros2-generic")
    (log,) = discover([WBAG / "wbag_3.mcap"], profile)  # any of its files is the whole bag
    assert (log.kind, log.path) == ("rosbag2", WBAG)
    assert [p.name for p in log.files()] == ["metadata.yaml"] + [f"wbag_{k}.mcap" for k in range(5)]
    read: dict[str, int] = {}
    with _open_rosbags(log, profile) as (topics, messages):
        assert {t.topic: t.count for t in topics} == counts
        for key, _log_ns, msg in messages({t.key for t in topics}):
            topic = next(t.topic for t in topics if t.key == key)
            assert msg.data.startswith("Hello, world!")
            read[topic] = read.get(topic, 0) + 1
    assert read == counts
    outcome = run(store, WBAG, "ros2-generic")  # std_msgs/String only: nothing to map
    assert outcome.status == "failed"
    for topic, count in counts.items():
        assert f"{topic} (std_msgs/msg/String, {count} messages)" in (outcome.error or "")
