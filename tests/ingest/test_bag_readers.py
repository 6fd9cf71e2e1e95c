"""The bag and MCAP readers, end to end on real files written with rosbags' and mcap's writers.

Every log goes through discover -> ingest -> the store, and the normalised file is read back
and compared with the analytic signals the test bags were written from (see tests/bags.py).
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bags import (
    DURATION_S,
    GNSS,
    IMU,
    JOINTS_STREAM,
    LATENCY_NS,
    STREAMS,
    T0_NS,
    VELOCITY_ENU,
    WRENCH_FL,
    WRENCH_FR,
    WRITERS,
    Stream,
    build,
    listing,
    overwrite_middle,
    ros2_typestore,
    seconds,
    storage_file,
    strip_definitions,
    truncate,
    wrench_message,
    wrench_values,
    write_mcap,
    write_mcap_cdr,
    write_mcap_json,
    write_profile,
    write_ros1,
    write_rosbag2,
    write_split_rosbag2,
)
from rosbags.typesys import get_types_from_msg

from terrainlog.cli import main
from terrainlog.errors import SourceError
from terrainlog.ingest import LogOutcome, discover, ingest
from terrainlog.ingest.series import SeriesBuilder, SpilledValues
from terrainlog.normalized import NormalizedLog
from terrainlog.profiles import load_profile
from terrainlog.store import Store

ENU = ("east", "north", "up")
GEODESY_TOL_M = 1e-5
KINDS = {
    "ros1": "ros1",
    "rosbag2-sqlite3": "rosbag2",
    "rosbag2-mcap": "rosbag2",
    "mcap-cdr": "mcap",
    "mcap-json": "mcap",
}


# --- helpers ---------------------------------------------------------------------------------


@pytest.fixture
def store(tmp_path: Path) -> Store:
    return Store.open(tmp_path / "store", create=True)


def run(store: Store, paths: list[Path], profile: str = "ros2-generic") -> list[LogOutcome]:
    prof = load_profile(profile)
    return ingest(store, discover(paths, prof), prof)


def ingest_one(store: Store, path: Path, profile: str = "ros2-generic") -> LogOutcome:
    (outcome,) = run(store, [path], profile)
    assert outcome.status == "ingested", outcome.error
    return outcome


def row_of(store: Store, log_id: str | None) -> dict[str, Any]:
    rows = [r for r in store.logs_table().to_pylist() if r["log_id"] == log_id]
    assert len(rows) == 1
    return rows[0]


def open_log(store: Store, log_id: str | None) -> NormalizedLog:
    return NormalizedLog(store.objects.path_of(row_of(store, log_id)["object_sha256"]))


def max_second_derivative(stream: Stream, field: str, duration_s: float) -> float:
    """max |f''| of one analytic field over the log, by central differences on a fine grid."""
    dt = 1e-3
    t = np.arange(-0.01, duration_s + 0.03, dt)
    f = stream.values(t)[field]
    return float(np.max(np.abs(f[2:] - 2 * f[1:-1] + f[:-2])) / dt**2)


def assert_matches_truth(
    log: NormalizedLog,
    stream: Stream,
    fields: list[str] | None = None,
    duration_s: float = DURATION_S,
) -> None:
    """The normalised channel, interpolated at the source's header stamps, equals the analytic
    signal within the error of linear interpolation (source -> clock -> source stamps)."""
    truth_fields = fields or list(stream.values(np.zeros(1)))
    assert set(truth_fields) <= set(log.channels[stream.channel].fields)
    samples = log.read(stream.channel, truth_fields)
    clock_s = seconds(log.times_ns())[samples.valid]
    src_ns = stream.stamps_ns(duration_s)
    src_s = seconds(src_ns)
    inside = (src_s >= clock_s[0] - 1e-12) & (src_s <= clock_s[-1] + 1e-12)
    assert inside.sum() >= len(src_s) - 2, "the clock covers the source but at its two ends"
    truth = stream.values(src_s[inside])
    h_src, h_clk = stream.period_s, 1.0 / log.rate_hz
    for i, field in enumerate(truth_fields):
        got = np.interp(src_s[inside], clock_s, samples.values[i][samples.valid])
        bound = (h_src**2 + h_clk**2) / 8 * max_second_derivative(stream, field, duration_s)
        tol = 1.5 * bound + 1e-11 * (1 + float(np.max(np.abs(truth[field]))))
        if field in ENU:  # the test's small-displacement geodesy is good to about 1e-6 m
            tol += GEODESY_TOL_M
        err = float(np.max(np.abs(got - truth[field])))
        assert err <= tol, f"{stream.topic} {field}: error {err:.3g} > tolerance {tol:.3g}"


def check_all_channels(log: NormalizedLog, streams: tuple[Stream, ...] = STREAMS) -> None:
    assert log.clock_start_ns == T0_NS  # header stamps, not log times (LATENCY_NS later)
    assert log.rate_hz == pytest.approx(IMU.rate_hz)  # the fastest channel
    for stream in streams:
        assert_matches_truth(log, stream)
    gnss = log.channels["gnss"]
    assert gnss.fields[-3:] == ["east", "north", "up"]
    assert dict(zip(gnss.fields, gnss.units, strict=True))["east"] == "m"
    wrench = log.channels["wrench"].fields
    for instance in ("wheel_fl_wrench", "wheel_fr_wrench"):
        assert {f"{instance}.force.{a}" for a in "xyz"} <= set(wrench)
        assert {f"{instance}.torque.{a}" for a in "xyz"} <= set(wrench)
    joints = log.channels["joints"]
    assert joints.fields == [
        f"{j}.{f}" for j in ("fl", "fr") for f in ("position", "velocity", "effort")
    ]
    assert dict(zip(joints.fields, joints.units, strict=True))["fl.position"] == "rad"


# --- every kind of log, through ros2-generic -------------------------------------------------


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_kind_ingests_with_source_values(tmp_path: Path, store: Store, kind: str) -> None:
    path = WRITERS[kind](tmp_path)
    outcome = ingest_one(store, path)
    assert outcome.channels == ["imu", "joints", "wrench", "gnss", "odometry"]
    assert outcome.warnings == []
    assert outcome.source_samples == sum(len(s.stamps_ns()) for s in STREAMS)
    assert row_of(store, outcome.log_id)["source_kind"] == KINDS[kind]
    with open_log(store, outcome.log_id) as log:
        check_all_channels(log)


def test_gnss_enu_is_the_known_displacement(tmp_path: Path, store: Store) -> None:
    outcome = ingest_one(store, write_mcap_cdr(tmp_path / "gnss.mcap", [IMU, GNSS]))
    with open_log(store, outcome.log_id) as log:
        samples = log.read("gnss", ["east", "north", "up"])
        t = seconds(log.times_ns())[samples.valid]
        truth = GNSS.values(t)
        for i, axis in enumerate(("east", "north", "up")):
            # linear motion: only the geodesy of the test's small-displacement formula differs
            np.testing.assert_allclose(samples.values[i][samples.valid], truth[axis], atol=1e-4)
        east = samples.values[0][samples.valid]
        assert east[-1] == pytest.approx(VELOCITY_ENU[0] * DURATION_S, abs=0.02)  # 1 m/s, 3 s


def test_log_stamps_when_the_profile_says_so(tmp_path: Path, store: Store) -> None:
    text = load_profile("ros2-generic").text.replace("stamp: header", "stamp: log")
    profile = write_profile(tmp_path / "log-stamps.yaml", text)
    outcome = ingest_one(store, write_ros1(tmp_path / "run.bag"), str(profile))
    with open_log(store, outcome.log_id) as log:
        assert log.clock_start_ns == T0_NS + LATENCY_NS


def test_cli_ingests_every_kind_in_one_call(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = [str(write(tmp_path)) for write in WRITERS.values()]
    argv = ["ingest", *paths, "--profile", "ros2-generic", "--store", str(tmp_path / "store")]
    assert main([*argv, "--jobs", "1", "--json", "--no-progress"]) == 0
    outcomes = json.loads(capsys.readouterr().out)
    assert [o["status"] for o in outcomes] == ["ingested"] * len(paths)
    store = Store.open(tmp_path / "store")
    rows = store.logs_table().to_pylist()
    assert sorted(r["source_kind"] for r in rows) == sorted(KINDS.values())
    assert len({r["log_id"] for r in rows}) == len(paths)
    for row in rows:
        with NormalizedLog(store.objects.path_of(row["object_sha256"])) as log:
            check_all_channels(log)


def test_reingesting_changes_nothing(tmp_path: Path, store: Store) -> None:
    path = write_rosbag2(tmp_path / "run", "mcap")
    first = ingest_one(store, path)
    before = listing(store.root)
    (again,) = run(store, [path])
    assert (again.status, again.log_id) == ("unchanged", first.log_id)
    assert listing(store.root) == before


def test_files_beside_a_rosbag2_bag_are_not_part_of_it(tmp_path: Path, store: Store) -> None:
    path = write_rosbag2(tmp_path / "run", "sqlite3")
    first = ingest_one(store, path)
    (path / "notes.txt").write_text("driven on gravel\n")
    (log,) = discover([path], load_profile("ros2-generic"))
    assert log.files() == [path / "metadata.yaml", storage_file(path)]
    (again,) = run(store, [path])
    assert (again.status, again.log_id) == ("unchanged", first.log_id)


# --- split rosbag2 bags ------------------------------------------------------------------------


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_split_rosbag2_is_read_whole(tmp_path: Path, store: Store, storage: str) -> None:
    path = write_split_rosbag2(tmp_path / "split", storage, parts=3)
    suffix = ".mcap" if storage == "mcap" else ".db3"
    parts = sorted(p.name for p in path.glob(f"*{suffix}"))
    assert parts == [f"split_{k}{suffix}" for k in range(3)]
    profile = load_profile("ros2-generic")
    (log,) = discover([path / parts[1]], profile)  # one of its files names the whole bag
    assert (log.kind, log.path) == ("rosbag2", path)
    assert [p.name for p in log.files()] == ["metadata.yaml", *parts]
    (outcome,) = ingest(store, [log], profile)
    assert outcome.status == "ingested", outcome.error
    assert outcome.source_samples == sum(len(s.stamps_ns()) for s in STREAMS)
    row = row_of(store, outcome.log_id)
    assert [f["path"] for f in row["source_files"]] == ["metadata.yaml", *parts]
    with open_log(store, outcome.log_id) as log_file:
        check_all_channels(log_file)


# --- plain MCAP variants -----------------------------------------------------------------------


def test_mcap_mixing_json_and_cdr_channels(tmp_path: Path, store: Store) -> None:
    encodings = {IMU.topic: "json", WRENCH_FL.topic: "cdr", WRENCH_FR.topic: "json"}
    path = write_mcap(tmp_path / "mixed.mcap", [IMU, WRENCH_FL, WRENCH_FR], encodings=encodings)
    outcome = ingest_one(store, path)
    assert outcome.channels == ["imu", "wrench"]
    with open_log(store, outcome.log_id) as log:
        for stream in (IMU, WRENCH_FL, WRENCH_FR):
            assert_matches_truth(log, stream)


def test_mcap_with_ros1_messages(tmp_path: Path, store: Store) -> None:
    path = write_mcap(tmp_path / "ros1.mcap", STREAMS, encoding="ros1")
    with open_log(store, ingest_one(store, path).log_id) as log:
        check_all_channels(log)


@pytest.mark.parametrize(
    "options",
    [
        {"use_statistics": False},
        {"use_summary_offsets": False, "use_chunking": False},
        {"repeat_channels": False, "repeat_schemas": False},
    ],
    ids=["no-statistics", "unchunked", "summary-without-channels"],
)
def test_mcap_without_optional_records(
    tmp_path: Path, store: Store, options: dict[str, Any]
) -> None:
    path = write_mcap(tmp_path / "lean.mcap", [IMU, JOINTS_STREAM, GNSS], **options)
    with open_log(store, ingest_one(store, path).log_id) as log:
        for stream in (IMU, JOINTS_STREAM, GNSS):
            assert_matches_truth(log, stream)


# --- profiles choosing topics ------------------------------------------------------------------

TOPIC_PROFILE = """\
name: topic-test
format: bag
checks: {{gravity: false}}
channels:
  imu:
    required: true
    from: {{{source}}}
    fields:
      linear_acceleration.x: {{path: linear_acceleration.x}}
"""


def test_topic_and_type_must_both_match(tmp_path: Path, store: Store) -> None:
    bag = write_rosbag2(tmp_path / "run", "mcap", [IMU, WRENCH_FL])
    source = f"topic: {WRENCH_FL.topic}, type: sensor_msgs/msg/Imu"
    profile = write_profile(tmp_path / "p.yaml", TOPIC_PROFILE.format(source=source))
    (outcome,) = run(store, [bag], str(profile))
    assert outcome.status == "failed"
    assert f"{WRENCH_FL.topic} of type sensor_msgs/msg/Imu" in (outcome.error or "")


def test_ros1_type_spelling_in_a_profile(tmp_path: Path, store: Store) -> None:
    bag = write_ros1(tmp_path / "run.bag", [IMU])
    profile = write_profile(
        tmp_path / "p.yaml", TOPIC_PROFILE.format(source="type: sensor_msgs/Imu")
    )
    with open_log(store, ingest_one(store, bag, str(profile)).log_id) as log:
        assert_matches_truth(log, IMU, ["linear_acceleration.x"])


INSTANCE_PROFILE = r"""
name: wheels
format: bag
checks: {gravity: false}
channels:
  wrench:
    from: {type: geometry_msgs/msg/WrenchStamped}
    multiple: instances
    instance: '%s'
    fields:
      "{name}.force.z": {path: wrench.force.z}
      "{name}.torque.y": {path: wrench.torque.y}
"""


def _wheel(topic: str, instance: str, phase: float) -> Stream:
    return Stream(
        topic,
        WRENCH_FL.msgtype,
        "wrench",
        100.0,
        900_000,
        wrench_values(instance, phase),
        wrench_message(instance, phase),
    )


def test_instance_names_from_the_profiles_pattern(tmp_path: Path, store: Store) -> None:
    fl, fr = _wheel("/wheel_fl/wrench", "fl", 0.0), _wheel("/wheel_fr/wrench", "fr", 2.0)
    other = _wheel("/ft/raw", "raw", 1.0)
    bag = write_rosbag2(tmp_path / "run", "mcap", [fl, fr, other])
    text = INSTANCE_PROFILE % r"^/wheel_(?P<name>\w+)/wrench$"
    outcome = ingest_one(store, bag, str(write_profile(tmp_path / "p.yaml", text)))
    assert any("/ft/raw does not match the instance pattern" in w for w in outcome.warnings)
    with open_log(store, outcome.log_id) as log:
        assert sorted(log.channels["wrench"].fields) == [
            "fl.force.z",
            "fl.torque.y",
            "fr.force.z",
            "fr.torque.y",
        ]
        for stream, name in ((fl, "fl"), (fr, "fr")):
            assert_matches_truth(log, stream, [f"{name}.force.z", f"{name}.torque.y"])


def test_two_topics_making_one_instance(tmp_path: Path, store: Store) -> None:
    bag = write_rosbag2(tmp_path / "run", "mcap", [WRENCH_FL, WRENCH_FR])
    profile = write_profile(tmp_path / "p.yaml", INSTANCE_PROFILE % "(?P<name>wheel)")
    before = listing(store.root)
    (outcome,) = run(store, [bag], str(profile))
    assert outcome.status == "failed"
    assert f"{bag}: channel wrench: topics /wheel_fl/wrench and /wheel_fr/wrench" in (
        outcome.error or ""
    )
    assert listing(store.root) == before


# --- bad input: a clear error naming the file, and an untouched store --------------------------


def _bag(tmp: Path) -> Path:
    return write_ros1(tmp / "cut.bag")


def _damaged_db3(tmp: Path) -> Path:
    bag = write_rosbag2(tmp / "damaged", "sqlite3")
    overwrite_middle(storage_file(bag))
    return bag


def _db3_short(tmp: Path) -> Path:
    """A db3 that lost its last messages (a cut tail, a crashed copy): metadata.yaml still
    counts them. sqlite opens and reads it without complaint."""
    bag = write_rosbag2(tmp / "short", "sqlite3")
    with sqlite3.connect(storage_file(bag)) as db:
        db.execute("DELETE FROM messages WHERE id > (SELECT max(id) - 5 FROM messages)")
    db.close()
    return bag


def _empty_db3(tmp: Path) -> Path:
    bag = write_rosbag2(tmp / "hollow", "sqlite3")
    storage_file(bag).write_bytes(b"")
    return bag


def _cut_rosbag2_mcap(tmp: Path) -> Path:
    bag = write_rosbag2(tmp / "cutmcap", "mcap")
    truncate(storage_file(bag))
    return bag


def _empty(name: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        (tmp / name).write_bytes(b"")
        return tmp / name

    return make


BAD: dict[str, tuple[Callable[[Path], Path], str, tuple[str, ...]]] = {
    # case: (make it, the file the error must name, words the error must hold)
    "ros1-truncated": (lambda t: truncate(_bag(t)), "cut.bag", ("ROS 1 bag", "damaged")),
    "mcap-truncated": (
        lambda t: truncate(write_mcap_cdr(t / "cut.mcap")),
        "cut.mcap",
        ("truncated",),
    ),
    "mcap-overwritten": (
        lambda t: overwrite_middle(write_mcap_json(t / "garbled.mcap")),
        "garbled.mcap",
        ("damaged",),
    ),
    "mcap-cdr-overwritten": (
        lambda t: overwrite_middle(write_mcap_cdr(t / "garbled.mcap")),
        "garbled.mcap",
        ("damaged",),
    ),
    "bag-empty": (_empty("empty.bag"), "empty.bag", ("empty",)),
    "mcap-empty": (_empty("empty.mcap"), "empty.mcap", ("empty",)),
    "db3-damaged": (_damaged_db3, "damaged.db3", ("malformed",)),
    "db3-short": (_db3_short, "short", ("truncated", "messages by its index, but only")),
    "db3-empty": (_empty_db3, "hollow.db3", ("empty",)),
    "rosbag2-mcap-truncated": (_cut_rosbag2_mcap, "cutmcap", ("rosbag2", "truncated")),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_fails_clearly_and_leaves_the_store(
    tmp_path: Path, store: Store, case: str
) -> None:
    make, names, words = BAD[case]
    path = make(tmp_path)
    before = listing(store.root)
    (outcome,) = run(store, [path])
    assert outcome.status == "failed"
    error = outcome.error or ""
    assert names in error, error
    for word in words:
        assert word in error, error
    assert "unexpected" not in error, error
    assert listing(store.root) == before
    assert store.log_ids() == set()


def test_cli_fails_bad_logs_and_ingests_good_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_rosbag2(tmp_path / "good", "mcap")
    bad = [
        truncate(write_ros1(tmp_path / "cut.bag")),
        _empty("empty.mcap")(tmp_path),
        _damaged_db3(tmp_path),
        tmp_path / "missing.bag",
    ]
    root = tmp_path / "store"
    argv = ["ingest", *map(str, [*bad, good]), "--profile", "ros2-generic", "--store", str(root)]
    assert main([*argv, "--jobs", "1", "--no-progress"]) == 1
    err = capsys.readouterr().err
    for path in bad:
        assert str(path) in err
    assert "unexpected" not in err
    store = Store.open(root)
    (row,) = store.logs_table().to_pylist()
    assert row["name"] == "good"
    objects = {p for p in (root / "objects").rglob("*") if p.is_file()}
    shas = {row["object_sha256"], *(f["sha256"] for f in row["source_files"])}
    assert objects == {store.objects.path_of(sha) for sha in shas}  # the good log's, no more
    with open_log(store, row["log_id"]) as log:
        check_all_channels(log)


REQUIRED_IMU = """\
name: needs-imu
format: bag
channels:
  imu:
    required: true
    from: {type: sensor_msgs/msg/Imu}
    fields:
      linear_acceleration.x: {path: linear_acceleration.x}
  wrench:
    from: {type: geometry_msgs/msg/WrenchStamped}
    multiple: instances
    fields:
      "{name}.force.z": {path: wrench.force.z}
"""


def test_required_channel_missing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    profile = write_profile(tmp_path / "needs-imu.yaml", REQUIRED_IMU)
    no_imu = write_rosbag2(tmp_path / "no_imu", "sqlite3", [WRENCH_FL, WRENCH_FR])
    root = tmp_path / "store"
    Store.open(root, create=True)
    before = listing(root)
    argv = ["ingest", str(no_imu), "--profile", str(profile), "--store", str(root)]
    assert main([*argv, "--jobs", "1", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert str(no_imu) in err
    assert "requires channel imu" in err
    count = len(WRENCH_FL.stamps_ns())
    assert f"{WRENCH_FL.topic} (geometry_msgs/msg/WrenchStamped, {count} messages)" in err
    assert listing(root) == before


def test_no_matching_topic_lists_the_topics(tmp_path: Path, store: Store) -> None:
    (outcome,) = run(store, [write_mcap_json(tmp_path / "x.mcap", [])])
    assert outcome.status == "failed"
    assert "x.mcap" in (outcome.error or "")
    assert "no topic matches any channel of profile ros2-generic" in (outcome.error or "")


# --- message types the log does not define ----------------------------------------------------

WHEEL_LOAD = "float64 force_z\nfloat64 torque_z\n"
WHEEL_LOAD_TYPE = "acme_msgs/msg/WheelLoad"


def _wheel_load_stream() -> Stream:
    def values(t: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "hub.force.z": 50 + 0 * np.asarray(t) + np.asarray(t),
            "hub.torque.z": -np.asarray(t),
        }

    def message(t: float) -> dict[str, Any]:
        return {"force_z": 50.0 + t, "torque_z": -t}

    return Stream("/hub/load", WHEEL_LOAD_TYPE, "wrench", 100.0, 0, values, message)


WHEEL_PROFILE = """\
name: acme
format: bag
stamp: log
checks: {gravity: false}
channels:
  wrench:
    from: {topic: /hub/load}
    fields:
      "hub.force.z": {path: force_z}
      "hub.torque.z": {path: torque_z}
"""


def _undefined_type_bag(tmp_path: Path) -> Path:
    store = ros2_typestore()
    store.register(get_types_from_msg(WHEEL_LOAD, WHEEL_LOAD_TYPE))
    bag = write_rosbag2(tmp_path / "acme", "sqlite3", [_wheel_load_stream()], typestore=store)
    strip_definitions(storage_file(bag))  # as bags before ROS 2 Iron: no definitions inside
    return bag


def test_unknown_message_type(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _undefined_type_bag(tmp_path)
    profile = write_profile(tmp_path / "acme.yaml", WHEEL_PROFILE)
    root = tmp_path / "store"
    good = write_mcap_cdr(tmp_path / "good.mcap", [IMU])
    argv = ["ingest", str(bag), str(good), "--profile", "ros2-generic", "--store", str(root)]
    assert main([*argv, "--jobs", "1", "--no-progress"]) == 1  # ros2-generic: no match
    assert [r["name"] for r in Store.open(root).logs_table().to_pylist()] == ["good"]
    before = listing(root)
    argv = ["ingest", str(bag), "--profile", str(profile), "--store", str(root)]
    assert main([*argv, "--jobs", "1", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert str(bag) in err
    assert f"topic /hub/load has message type {WHEEL_LOAD_TYPE}" in err
    assert "types:" in err
    assert listing(root) == before


def test_profile_types_define_an_unknown_type(tmp_path: Path, store: Store) -> None:
    bag = _undefined_type_bag(tmp_path)
    body = "\n".join(f"    {line}" for line in WHEEL_LOAD.splitlines())
    text = f"{WHEEL_PROFILE}types:\n  {WHEEL_LOAD_TYPE}: |\n{body}\n"
    profile = write_profile(tmp_path / "acme.yaml", text)
    outcome = ingest_one(store, bag, str(profile))
    with open_log(store, outcome.log_id) as log:
        samples = log.read("wrench", ["hub.force.z", "hub.torque.z"])
        t = seconds(log.times_ns()) - LATENCY_NS / 1e9  # stamp: log
        np.testing.assert_allclose(samples.values[0], 50 + t, atol=1e-9)
        np.testing.assert_allclose(samples.values[1], -t, atol=1e-9)


def test_a_field_the_messages_lack(tmp_path: Path, store: Store) -> None:
    text = TOPIC_PROFILE.format(source="type: sensor_msgs/msg/Imu").replace(
        "linear_acceleration.x}", "linear_acceleration.q}"
    )
    profile = write_profile(tmp_path / "p.yaml", text)
    before = listing(store.root)
    (outcome,) = run(store, [write_ros1(tmp_path / "run.bag", [IMU])], str(profile))
    assert outcome.status == "failed"
    error = outcome.error or ""
    assert "run.bag" in error
    assert "topic /imu/data (sensor_msgs/msg/Imu) lacks a field" in error
    assert "(linear_acceleration.q)" in error
    assert listing(store.root) == before


def test_missing_path_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such file or folder"):
        discover([tmp_path / "nowhere.bag"], load_profile("ros2-generic"))


def test_lone_db3_points_at_reindex(tmp_path: Path) -> None:
    bag = write_rosbag2(tmp_path / "run", "sqlite3", [IMU])
    db3 = storage_file(bag)
    (bag / "metadata.yaml").unlink()
    with pytest.raises(SourceError, match="reindex"):
        discover([db3], load_profile("ros2-generic"))


# --- bounded memory ----------------------------------------------------------------------------


def test_series_builder_spills_past_its_memory_limit(tmp_path: Path) -> None:
    fields = ["a", "b", "c"]
    spill = tmp_path / "imu.f64"
    builder = SeriesBuilder(
        "imu", fields, ["m/s^2"] * 3, "/imu", spill, chunk_rows=100, memory_limit=4096
    )
    t = np.arange(5000, dtype=np.int64) * 5_000_000
    rows = np.column_stack([np.sin(t / 1e9), np.cos(t / 1e9), t / 1e9])
    for ti, row in zip(t[:3000], rows[:3000], strict=True):
        builder.append(int(ti), list(row))
    builder.extend(t[3000:], rows[3000:])
    series = builder.finish()
    assert spill.stat().st_size == rows.nbytes  # every value went to disk
    assert isinstance(series.values, SpilledValues)  # read from disk on demand
    np.testing.assert_array_equal(series.t_ns, t)
    np.testing.assert_array_equal(np.asarray(series.values), rows)


def test_series_builder_under_its_limit_stays_in_memory(tmp_path: Path) -> None:
    spill = tmp_path / "x.f64"
    builder = SeriesBuilder("imu", ["a"], ["1"], "/x", spill, chunk_rows=10)
    for i in range(25):
        builder.append(i, [math.sqrt(i)])
    series = builder.finish()
    assert not spill.exists()
    np.testing.assert_array_equal(series.values[:, 0], np.sqrt(np.arange(25)))


def test_messages_are_built_with_rosbags_types() -> None:
    """The helper itself: messages carry the analytic values the tests compare with."""
    store = ros2_typestore()
    msg = build(store, IMU.msgtype, IMU.message(0.125))
    assert msg.linear_acceleration.x == pytest.approx(0.5 * math.sin(2 * math.pi * 0.125))
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == T0_NS + 125_000_000
    assert msg.orientation_covariance.shape == (9,)


SCALED_PROFILE = """\
name: scaled
format: bag
checks: {gravity: false}
channels:
  imu:
    from: {type: sensor_msgs/msg/Imu}
    fields:
      linear_acceleration.x: {path: linear_acceleration.x, unit: g}
      angular_velocity.z: {path: angular_velocity.z, unit: deg/s, scale: 2.0, offset: 1.5}
"""


def test_units_scale_and_offset_convert_bag_values(tmp_path: Path, store: Store) -> None:
    bag = write_rosbag2(tmp_path / "run", "mcap", [IMU])
    plain = ingest_one(store, bag)  # ros2-generic: the bag's numbers as they are
    scaled = ingest_one(store, bag, str(write_profile(tmp_path / "s.yaml", SCALED_PROFILE)))
    with open_log(store, plain.log_id) as a, open_log(store, scaled.log_id) as b:
        raw = a.read("imu", ["linear_acceleration.x", "angular_velocity.z"])
        got = b.read("imu", ["linear_acceleration.x", "angular_velocity.z"])
    assert np.ptp(raw.values[1][raw.valid]) > 0.1  # a moving signal: the check can fail
    np.testing.assert_allclose(got.values[0], raw.values[0] * 9.80665, rtol=1e-12)
    np.testing.assert_allclose(got.values[1], raw.values[1] * np.pi / 180 * 2.0 + 1.5, rtol=1e-12)
