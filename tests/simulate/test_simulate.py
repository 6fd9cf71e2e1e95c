"""terrainlog.simulate: synthetic legged-robot bags, their truth, and their ingest.

Every test works on real files: bags written with rosbags' writer and read back with
rosbags' AnyReader, parquet truth files, and a store filled through the CLI.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from rosbags.highlevel import AnyReader
from scipy.signal import savgol_filter

from terrainlog.cli import main
from terrainlog.normalized import NormalizedLog
from terrainlog.profiles import builtin_profiles, load_profile
from terrainlog.simulate import (
    JOINTS_MSG,
    JOINTS_TYPE,
    ROBOTS,
    TAXELS_MSG,
    TAXELS_TYPE,
    TERRAINS,
    SimulatedLog,
    load_truth,
    simulate,
)
from terrainlog.store import Store

HEXAPOD_LEGS = ["lf", "lm", "lr", "rf", "rm", "rr"]
DURATION_S = 12.0  # past one generation chunk (2048 samples), so chunk seams are covered


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> SimulatedLog:
    # Half-metre patches: the 3 m walk crosses all six terrains.
    return simulate(tmp_path_factory.mktemp("sim"), duration_s=DURATION_S, patch_m=0.5, seed=3)


@pytest.fixture(scope="module")
def ingested(sim: SimulatedLog, tmp_path_factory: pytest.TempPathFactory) -> Path:
    store = tmp_path_factory.mktemp("store") / "store"
    argv = ["ingest", str(sim.bag), "--profile", "sim-hexapod", "--store", str(store)]
    assert main([*argv, "--no-progress", "--jobs", "1"]) == 0
    rows = Store.open(store).logs_table().to_pylist()
    assert len(rows) == 1
    return Path(Store.open(store).objects.path_of(rows[0]["object_sha256"]))


def read_topic(bag: Path, topic: str) -> tuple[list[int], list[Any]]:
    """Log times and decoded messages of one topic, read with rosbags."""
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        out = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(conns)]
    return [t for t, _ in out], [m for _, m in out]


def intervals(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def hysteresis(values: np.ndarray, on: float, off: float) -> np.ndarray:
    out = np.zeros(len(values), dtype=bool)
    state = False
    for i, v in enumerate(values):
        state = v > on if not state else v >= off
        out[i] = state
    return out


# --- the bag ---------------------------------------------------------------------------------


def test_bag_has_the_expected_topics_and_counts(sim: SimulatedLog) -> None:
    n = sim.samples
    assert n == round(DURATION_S * 200)
    with AnyReader([sim.bag]) as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert reader.start_time == sim.start_ns
    expected = {
        "/imu/data": ("sensor_msgs/msg/Imu", n),
        "/joint_telemetry": (JOINTS_TYPE, n),
        "/odom": ("nav_msgs/msg/Odometry", n // 4),
        "/gnss/fix": ("sensor_msgs/msg/NavSatFix", n // 20),
        "/terrain": ("std_msgs/msg/String", n),  # the source labels
    }
    for leg in HEXAPOD_LEGS:
        expected[f"/leg_{leg}/accel"] = ("geometry_msgs/msg/Vector3Stamped", n)
        expected[f"/foot_{leg}/taxels"] = (TAXELS_TYPE, n)
        expected[f"/foot_{leg}/wrench"] = ("geometry_msgs/msg/WrenchStamped", n)
    assert topics == expected
    assert sim.messages == {t: c for t, (_, c) in expected.items()}
    assert (sim.bag / f"{sim.name}.mcap").is_file()


def test_messages_carry_the_samples(sim: SimulatedLog) -> None:
    truth = load_truth(sim)
    times, wrenches = read_topic(sim.bag, "/foot_lf/wrench")
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in wrenches]
    assert times == stamps == truth.time_ns.tolist()
    assert wrenches[0].header.frame_id == "foot_lf"
    fz = np.array([m.wrench.force.z for m in wrenches])
    stance = truth.stance("lf")
    assert np.abs(fz[~stance]).max() < 1.5  # sensor noise only
    assert np.median(fz[stance]) > 8.0
    _, taxels = read_topic(sim.bag, "/foot_lf/taxels")
    normal = np.array([m.normal for m in taxels])
    assert normal.shape == (sim.samples, 6)
    assert np.corrcoef(normal.sum(axis=1), fz)[0, 1] > 0.99
    _, joints = read_topic(sim.bag, "/joint_telemetry")
    names = [f"{leg}_{j}" for leg in HEXAPOD_LEGS for j in ("coxa", "femur", "tibia")]
    assert list(joints[0].name) == names
    assert all(len(getattr(joints[0], a)) == 18 for a in ("position", "current"))
    _, imu = read_topic(sim.bag, "/imu/data")
    az = np.array([m.linear_acceleration.z for m in imu])
    assert abs(az.mean() - 9.81) < 0.1  # the IMU measures the weight the legs carry
    _, fixes = read_topic(sim.bag, "/gnss/fix")
    assert fixes[0].status.status == 2  # differential fix
    assert abs(fixes[-1].latitude - fixes[0].latitude) < 1e-3


# --- determinism -----------------------------------------------------------------------------


def test_same_seed_same_files_other_seed_other_files(tmp_path: Path) -> None:
    args: dict[str, Any] = {"duration_s": 3.0, "seed": 7}
    a = simulate(tmp_path / "a", **args)
    b = simulate(tmp_path / "b", **args)
    c = simulate(tmp_path / "c", duration_s=3.0, seed=8)
    data = [(log.bag / f"{log.name}.mcap").read_bytes() for log in (a, b)]
    assert data[0] == data[1]
    assert pq.read_table(a.truth).equals(pq.read_table(b.truth))
    assert pq.read_table(a.stances).equals(pq.read_table(b.stances))
    _, fa = read_topic(a.bag, "/leg_lf/accel")
    _, fc = read_topic(c.bag, "/leg_lf/accel")
    assert [m.vector.x for m in fa] != [m.vector.x for m in fc]


# --- the truth -------------------------------------------------------------------------------


def test_truth_matches_the_bag_and_the_gait(sim: SimulatedLog) -> None:
    truth = load_truth(sim.bag)
    assert truth.legs == HEXAPOD_LEGS
    assert truth.samples.num_rows == sim.samples
    assert np.all(np.diff(truth.time_ns) == 5_000_000)  # no seam between chunks
    with AnyReader([sim.bag]) as reader:
        assert truth.time_ns[0] == reader.start_time
        assert truth.time_ns[-1] == reader.end_time - 1  # rosbags' end is exclusive
    for leg in HEXAPOD_LEGS:
        stance = truth.stance(leg)
        assert abs(stance.mean() - sim.duty) < 0.03
        starts, ends = truth.intervals(leg)
        assert len(starts) >= 10 and sim.stance_counts[leg] == len(starts)
        mask_starts, mask_ends = intervals(stance)
        assert np.array_equal(starts, mask_starts) and np.array_equal(ends, mask_ends)
    # Tripod: lf, rm, lr stand together, half a cycle away from rf, lm, rr.
    a, b = truth.stance("lf"), truth.stance("rf")
    for leg in ("rm", "lr"):
        assert np.array_equal(truth.stance(leg), a)
    for leg in ("lm", "rr"):
        assert np.array_equal(truth.stance(leg), b)
    starts_a, starts_b = truth.intervals("lf")[0], truth.intervals("rf")[0]
    half = 0.5 / sim.gait_hz * sim.rate_hz
    gaps = [s - starts_a[starts_a < s].max() for s in starts_b if (starts_a < s).any()]
    assert np.allclose(gaps, half, atol=0.05 * half)
    assert (a | b).all()  # duty 0.6 > 0.5: a tripod always stands
    table = truth.stances.to_pylist()
    assert {r["leg"] for r in table} == set(HEXAPOD_LEGS)
    assert not table[0]["complete"] and table[len(HEXAPOD_LEGS)]["complete"]
    assert all(r["end_ns"] > r["start_ns"] for r in table)


def test_terrains_change_along_the_walk(sim: SimulatedLog) -> None:
    truth = load_truth(sim)
    terrain = truth.terrain
    seen = list(dict.fromkeys(terrain.tolist()))
    assert len(seen) >= 5 and set(seen) <= set(TERRAINS)
    assert list(sim.terrains) == seen
    assert sum(sim.terrain_samples.values()) == sim.samples
    softness = truth.samples.column("softness").to_numpy()
    for name in seen:
        assert np.all(softness[terrain == name] == TERRAINS[name].softness)
    # Stances carry the terrain under the foot, with its attributes.
    for row in truth.stances.to_pylist():
        assert row["stiffness"] == TERRAINS[row["terrain"]].stiffness
    assert truth.parameters["synthetic"] is True


def test_given_terrain_sequence_is_followed(tmp_path: Path) -> None:
    log = simulate(
        tmp_path, duration_s=8.0, terrains=["ice", "mud"], patch_m=0.4, seed=1, noise=0.0
    )
    patches = load_truth(log).parameters["terrain_patches"]
    assert patches[:4] == ["ice", "mud", "ice", "mud"]
    assert log.terrains == ("ice", "mud")


# --- ingest through the profile ---------------------------------------------------------------


def test_profile_is_valid_and_carries_the_message_types() -> None:
    assert main(["profile", "check", str(builtin_profiles()["sim-hexapod"])]) == 0
    profile = load_profile("sim-hexapod")
    assert profile.robot == "synthetic-hexapod"
    assert "SYNTHETIC" in profile.description
    assert profile.constants["legs"] == HEXAPOD_LEGS
    assert profile.constants["duty_factor"] == ROBOTS["hexapod"].duty
    assert profile.types == {TAXELS_TYPE: TAXELS_MSG, JOINTS_TYPE: JOINTS_MSG}
    quad = load_profile("sim-quadruped")
    assert quad.robot == "synthetic-quadruped"
    assert quad.constants["legs"] == ROBOTS["quadruped"].leg_names


def test_ingest_through_the_profile(sim: SimulatedLog, ingested: Path) -> None:
    truth = load_truth(sim)
    with NormalizedLog(ingested) as log:
        assert set(log.channels) == {
            "imu",
            "leg_accel",
            "taxels",
            "wrench",
            "joints",
            "gnss",
            "odometry",
            "source_label",  # the /terrain topic: the terrain under the body, per sample
            "travel",  # derived from the DGPS track for the profile's distance patches
        }
        assert log.sample_count == sim.samples
        assert log.rate_hz == 200.0
        assert log.times_ns().tolist() == truth.time_ns.tolist()
        # Instances are named from the topics by the profile's instance: patterns.
        accel = log.read("leg_accel")
        assert accel.fields[:3] == ["lf.x", "lf.y", "lf.z"]
        assert len(accel.fields) == 18
        taxels = log.channels["taxels"].fields
        assert taxels[:7] == [*(f"lf.normal_{i}" for i in range(6)), "lf.shear"]
        joints = log.channels["joints"].fields
        assert "lf_coxa.current" in joints and len(joints) == 72
        wrench = log.read("wrench", ["lf.force.z"])
        assert wrench.valid.all()
        _, msgs = read_topic(sim.bag, "/foot_lf/wrench")
        np.testing.assert_allclose(wrench.values[0], [m.wrench.force.z for m in msgs])
        gnss = log.read("gnss", ["east", "north"], stop=sim.samples - 20)
        east, north = (
            truth.samples.column("east_m").to_numpy(),
            truth.samples.column("north_m").to_numpy(),
        )
        fix = np.arange(0, sim.samples - 20, 20)
        assert np.abs(gnss.values[0, fix] - east[fix]).max() < 0.1
        assert np.abs(gnss.values[1, fix] - north[fix]).max() < 0.1
        meta = log.metadata["terrainlog"]
        assert meta["robot"] == "synthetic-hexapod"


# --- the signals -------------------------------------------------------------------------------


def test_noise_zero_gives_exact_signals(tmp_path: Path) -> None:
    quiet = simulate(tmp_path / "q", duration_s=4.0, noise=0.0, seed=2)
    noisy = simulate(tmp_path / "n", duration_s=4.0, noise=1.0, seed=2)
    stance = load_truth(quiet).stance("lm")
    _, q = read_topic(quiet.bag, "/foot_lm/wrench")
    _, n = read_topic(noisy.bag, "/foot_lm/wrench")
    fq = np.array([m.wrench.force.z for m in q])
    fn = np.array([m.wrench.force.z for m in n])
    assert np.all(fq[~stance] == 0.0) and np.all(fq[stance] > 0.0)
    assert np.std(fn[~stance]) > 0.05
    _, taxels = read_topic(quiet.bag, "/foot_lm/taxels")
    np.testing.assert_allclose([sum(m.normal) for m in taxels], fq, rtol=1e-12, atol=1e-12)
    _, accel = read_topic(quiet.bag, "/leg_lm/accel")
    ax = np.array([m.vector.x for m in accel])
    assert np.mean((ax < 0) == stance) > 0.99
    assert np.all(ax[~stance] > 1.0)


def test_force_threshold_reproduces_the_stances(sim: SimulatedLog, ingested: Path) -> None:
    truth = load_truth(sim)
    with NormalizedLog(ingested) as log:
        wrench = log.read("wrench")
        taxels = log.read("taxels")
    for leg in HEXAPOD_LEGS:
        fz = wrench.values[wrench.fields.index(f"{leg}.force.z")]
        normal = sum(taxels.values[taxels.fields.index(f"{leg}.normal_{i}")] for i in range(6))
        stance = truth.stance(leg)
        for signal in (fz, normal):
            found = hysteresis(signal, on=3.0, off=1.5)
            assert np.mean(found == stance) > 0.99
            starts, _ = intervals(found)
            true_starts, _ = intervals(stance)
            assert len(starts) == len(true_starts)
            assert np.abs(starts - true_starts).max() <= 1


def test_accelerometer_sign_follows_the_stances(sim: SimulatedLog, ingested: Path) -> None:
    truth = load_truth(sim)
    with NormalizedLog(ingested) as log:
        accel = log.read("leg_accel")
    for leg in HEXAPOD_LEGS:
        x = savgol_filter(accel.values[accel.fields.index(f"{leg}.x")], 9, 2)
        stance = truth.stance(leg)
        assert np.mean((x < 0) == stance) > 0.98
        assert np.median(x[stance]) < -1.0 < 1.0 < np.median(x[~stance])
        starts, _ = intervals(x < 0)
        true_starts, _ = intervals(stance)
        assert len(starts) == len(true_starts)
        assert np.median(np.abs(starts - true_starts)) <= 1


def test_soft_ground_loads_slower_and_sinks(tmp_path: Path) -> None:
    onset = {}
    for terrain in ("asphalt", "mud"):
        log = simulate(tmp_path / terrain, duration_s=3.0, terrains=[terrain], noise=0.0, seed=4)
        _, msgs = read_topic(log.bag, "/foot_lf/wrench")
        fz = np.array([m.wrench.force.z for m in msgs])
        starts, ends = intervals(load_truth(log).stance("lf"))
        i = starts[starts > 0][0]
        onset[terrain] = fz[i : i + 4] / fz[i : ends[ends > i][0]].max()
        _, joints = read_topic(log.bag, "/joint_telemetry")
        femur = np.array([m.position[1] for m in joints])  # lf_femur
        onset[f"{terrain}_femur"] = femur[i + 60 : i + 100].mean()
    assert onset["asphalt"][1] > onset["mud"][1]  # the stiff ground takes the load at once
    assert onset["mud"][0] > 0.25  # still a clear contact in the first sample
    # The foot sinks into mud (load / stiffness: millimetres), the femur follows it down.
    assert onset["asphalt_femur"] - onset["mud_femur"] > 0.02


# --- storage, robots, labels, errors ----------------------------------------------------------


def test_sqlite3_storage(tmp_path: Path) -> None:
    log = simulate(tmp_path, duration_s=1.0, storage="sqlite3", seed=5)
    assert (log.bag / f"{log.name}.db3").is_file()
    with AnyReader([log.bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        conn = next(c for c in reader.connections if c.topic == "/foot_rr/taxels")
        _, _, raw = next(iter(reader.messages([conn])))
        assert len(reader.deserialize(raw, conn.msgtype).normal) == 6
    assert counts["/imu/data"] == 200 and counts["/gnss/fix"] == 10


def test_quadruped_trots(tmp_path: Path) -> None:
    log = simulate(tmp_path, robot="quadruped", duration_s=4.0, seed=6)
    assert log.name == "sim-quadruped-4s-seed6" and log.profile == "sim-quadruped"
    truth = load_truth(log)
    assert truth.legs == ["lf", "rf", "lh", "rh"]
    assert np.array_equal(truth.stance("lf"), truth.stance("rh"))
    assert np.array_equal(truth.stance("rf"), truth.stance("lh"))
    assert not np.array_equal(truth.stance("lf"), truth.stance("rf"))
    with AnyReader([log.bag]) as reader:
        topics = {c.topic for c in reader.connections}
    assert "/leg_lh/accel" in topics and "/foot_rh/taxels" in topics


def test_everything_says_synthetic(sim: SimulatedLog) -> None:
    assert sim.name.startswith("sim-") and sim.bag.name == sim.name
    note = sim.note.read_text()
    assert note.startswith("# SYNTHETIC DATA") and f"`{sim.name}`: SYNTHETIC" in note
    meta = yaml.safe_load((sim.bag / "metadata.yaml").read_text())
    custom = meta["rosbag2_bagfile_information"]["custom_data"]
    assert custom["terrainlog.simulate.synthetic"] == "true"
    assert custom["terrainlog.simulate.robot_name"] == "synthetic-hexapod"
    for path in (sim.truth, sim.stances):
        assert path.name.startswith(sim.name)
        assert pq.read_schema(path).metadata[b"synthetic"] == b"true"
    assert sim.profile_path == builtin_profiles()["sim-hexapod"]


def test_a_name_gets_the_sim_prefix_and_nothing_is_overwritten(tmp_path: Path) -> None:
    log = simulate(tmp_path, duration_s=0.5, name="demo")
    assert log.name == "sim-demo"
    with pytest.raises(FileExistsError):
        simulate(tmp_path, duration_s=0.5, name="demo")
    assert "`sim-demo`" in (tmp_path / "SYNTHETIC.md").read_text()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"robot": "octopod"}, "robot 'octopod'"),
        ({"terrains": ["lava"]}, "unknown terrain 'lava'"),
        ({"duty": 1.2}, "duty must be"),
        ({"storage": "rosbag1"}, "storage 'rosbag1'"),
        ({"noise": -1.0}, "noise must be"),
    ],
)
def test_bad_arguments(tmp_path: Path, kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        simulate(tmp_path, duration_s=0.5, **kwargs)
    assert not any(tmp_path.glob("sim-*"))
