"""Robot profiles: the builtin ones load, and every malformed field is named in the error."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from terrainlog.cli import main
from terrainlog.errors import ProfileError
from terrainlog.profiles import builtin_profiles, load_profile

HUSKY = builtin_profiles()["husky-borealtc"]


@pytest.mark.parametrize("name", sorted(builtin_profiles()))
def test_builtin_profiles_load(name: str) -> None:
    profile = load_profile(name)
    assert profile.name == name
    assert profile.channels
    assert len(profile.sha256) == 64


def test_husky_profile_maps_the_borealtc_columns() -> None:
    profile = load_profile("husky-borealtc")
    assert profile.rate_hz == 100.0
    assert {f.source for f in profile.channels["imu"].fields} == {
        "wx",
        "wy",
        "wz",
        "ax",
        "ay",
        "az",
    }
    assert not profile.channels["imu"].required
    assert profile.channels["wheels"].required
    assert profile.constants["wheels"] == ["left", "right"]


def test_generic_profile_finds_topics_by_type() -> None:
    profile = load_profile("ros2-generic")
    assert profile.rate_hz is None  # the fastest source channel
    assert profile.channels["imu"].msgtype == "sensor_msgs/msg/Imu"
    assert profile.channels["wrench"].multiple == "instances"
    assert profile.channels["joints"].by_name is not None
    assert profile.channels["gnss"].enu


def _broken(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    raw = yaml.safe_load(HUSKY.read_text())
    edit(raw)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


CASES = [
    (lambda r: r.update(colour="red"), "colour", "unknown key"),
    (lambda r: r.pop("format"), "format", "required key is missing"),
    (lambda r: r.update(format="parquet"), "format", "expected one of csv, bag"),
    (lambda r: r.update(rate_hz=-5), "rate_hz", "expected a positive number"),
    (
        lambda r: r["channels"]["imu"]["fields"]["linear_acceleration.x"].update(unit="deg"),
        "channels.imu.fields.linear_acceleration.x.unit",
        "cannot be converted to 'm/s^2'",
    ),
    (
        lambda r: r["channels"]["imu"]["fields"]["linear_acceleration.x"].update(unit="furlong"),
        "channels.imu.fields.linear_acceleration.x.unit",
        "unknown unit 'furlong'",
    ),
    (
        lambda r: r["channels"]["imu"]["fields"].update({"speed.q": {"column": "q"}}),
        "channels.imu.fields.speed.q",
        "not a field of channel imu",
    ),
    (
        lambda r: r["channels"].update(sonar={"from": {"file": "imu"}, "fields": {}}),
        "channels.sonar",
        "unknown key",
    ),
    (
        lambda r: r["channels"]["imu"].update({"from": {"file": "gps"}}),
        "channels.imu.from.file",
        "expected one of the csv.files roles",
    ),
    (
        lambda r: r["csv"]["files"]["imu"].update(pattern="imu_(\\d+).csv"),
        "csv.files.imu.pattern",
        "(?P<run>...)",
    ),
    (
        lambda r: r["csv"]["files"]["imu"].update(pattern="imu_(?P<run>[0-9+.csv"),
        "csv.files.imu.pattern",
        "not a valid regular expression",
    ),
    (
        lambda r: r["csv"]["files"]["imu"]["time"].update(unit="fortnight"),
        "csv.files.imu.time.unit",
        "expected one of s, ms, us, ns, iso8601",
    ),
    (
        lambda r: r.update(timestamps={"duplicates": "average"}),
        "timestamps.duplicates",
        "expected one of drop, reject",
    ),
    (
        lambda r: r["channels"]["wheels"].update(required="yes"),
        "channels.wheels.required",
        "expected true or false",
    ),
]


@pytest.mark.parametrize(("edit", "field", "problem"), CASES)
def test_errors_name_file_field_and_expectation(
    tmp_path: Path,
    edit,
    field: str,
    problem: str,  # type: ignore[no-untyped-def]
) -> None:
    path = _broken(tmp_path, edit)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert info.value.field == field
    assert problem in info.value.problem
    assert str(path) in str(info.value)


def test_not_yaml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ProfileError, match="not valid YAML"):
        load_profile(bad)
    with pytest.raises(ProfileError, match="builtin profiles: husky-borealtc"):
        load_profile(tmp_path / "absent.yaml")


def test_profile_check_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["profile", "check", str(HUSKY)]) == 0
    assert "valid profile husky-borealtc" in capsys.readouterr().out
    path = _broken(tmp_path, lambda r: r.update(rate_hz="fast"))
    assert main(["profile", "check", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"{path}: rate_hz: expected a number, got 'fast'" in err


def test_profile_list_names_the_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["profile", "list"]) == 0
    out = capsys.readouterr().out
    assert "husky-borealtc" in out and "ros2-generic" in out
