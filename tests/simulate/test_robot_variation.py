"""Simulated robots that differ: body mass and sensor gains (`simulate(mass_kg=, gains=)`,
`terrainlog simulate --mass --gain --speed`), beside the gait and noise parameters there were.
Left at their defaults the files are the same as without them."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from rosbags.highlevel import AnyReader

from terrainlog.cli import main
from terrainlog.errors import SimulationError
from terrainlog.simulate import simulate

ARGS: dict[str, Any] = {"duration_s": 4.0, "seed": 3, "patch_m": 0.5}


def _digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _topic(bag: Path, topic: str, field: Any) -> np.ndarray:  # type: ignore[type-arg]
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        rows = [field(reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages(conns)]
    return np.asarray(rows, dtype=np.float64)


def _parameters(bag: Path) -> dict[str, Any]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    custom = meta["rosbag2_bagfile_information"]["custom_data"]
    found: dict[str, Any] = json.loads(custom["terrainlog.simulate.parameters"])
    return found


def _taxels(message: Any) -> list[float]:
    return [*message.normal, message.shear]


def _imu(message: Any) -> list[float]:
    a = message.linear_acceleration
    return [a.x, a.y, a.z]


def test_unit_gains_and_no_mass_write_the_default_files(tmp_path: Path) -> None:
    default = simulate(tmp_path / "a", **ARGS)
    same = simulate(tmp_path / "b", **ARGS, gains={"taxels": 1.0, "imu": 1.0})
    assert _digests(tmp_path / "a") == _digests(tmp_path / "b")
    assert not {"mass_kg", "gains"} & set(_parameters(default.bag))
    assert same.bag.name == default.bag.name


def test_gains_scale_their_group_s_readings_and_nothing_else(tmp_path: Path) -> None:
    base = simulate(tmp_path / "a", **ARGS)
    gained = simulate(tmp_path / "b", **ARGS, gains={"taxels": 2.5, "wrench": 0.5})
    plain = _topic(base.bag, "/foot_lf/taxels", _taxels)
    scaled = _topic(gained.bag, "/foot_lf/taxels", _taxels)
    np.testing.assert_allclose(scaled, 2.5 * plain, rtol=1e-6, atol=1e-9)
    force = lambda m: [m.wrench.force.z]  # noqa: E731
    np.testing.assert_allclose(
        _topic(gained.bag, "/foot_lf/wrench", force),
        0.5 * _topic(base.bag, "/foot_lf/wrench", force),
        rtol=1e-6,
        atol=1e-9,
    )
    np.testing.assert_array_equal(
        _topic(gained.bag, "/imu/data", _imu), _topic(base.bag, "/imu/data", _imu)
    )
    for plain_file, gained_file in ((base.truth, gained.truth), (base.stances, gained.stances)):
        # the truth is the robot's: the same rows (the files' metadata name the gains)
        assert (
            pq.read_table(plain_file)
            .replace_schema_metadata(None)
            .equals(pq.read_table(gained_file).replace_schema_metadata(None))
        )
    assert _parameters(gained.bag)["gains"] == {"taxels": 2.5, "wrench": 0.5}


def test_a_heavier_robot_presses_harder(tmp_path: Path) -> None:
    light = simulate(tmp_path / "a", **ARGS)
    heavy = simulate(tmp_path / "b", **ARGS, mass_kg=12.0)
    force = lambda m: [m.wrench.force.z]  # noqa: E731
    f_light = np.abs(_topic(light.bag, "/foot_lf/wrench", force)).mean()
    f_heavy = np.abs(_topic(heavy.bag, "/foot_lf/wrench", force)).mean()
    assert 1.6 < f_heavy / f_light < 2.4  # twice the weight over the same stances
    assert _parameters(heavy.bag)["mass_kg"] == 12.0


def test_cli_takes_mass_gains_and_speed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", str(tmp_path), "--duration", "3", "--mass", "9", "--speed", "0.3"]
    argv += ["--gain", "imu=1.5", "--gain", "joints=0.8", "--json"]
    assert main(argv) == 0
    bag = Path(json.loads(capsys.readouterr().out)["bag"])
    params = _parameters(bag)
    assert params["mass_kg"] == 9.0 and params["speed_mps"] == 0.3
    assert params["gains"] == {"imu": 1.5, "joints": 0.8}
    assert main(["simulate", str(tmp_path / "x"), "--gain", "imu"]) == 1
    assert "--gain 'imu': expected GROUP=NUMBER" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mass_kg": 0.0}, "mass_kg must be positive"),
        ({"gains": {"wheels": 2.0}}, "unknown sensor group 'wheels'"),
        ({"gains": {"imu": -1.0}}, "imu must be positive"),
    ],
)
def test_bad_robot_parameters(tmp_path: Path, kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(SimulationError, match=message):
        simulate(tmp_path, duration_s=1.0, **kwargs)
    assert not list(tmp_path.iterdir())
