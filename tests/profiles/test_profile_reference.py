"""The profile format: every problem in one run, finite numbers, UTF-8, file-name groups, and a
reference page generated from the validator's own key table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from terrainlog.errors import ProfileError
from terrainlog.profiles import CollectedProfileError, builtin_profiles, load_profile
from terrainlog.profiles.keys import SECTIONS, reference

ROOT = Path(__file__).resolve().parents[2]
HUSKY = builtin_profiles()["husky-borealtc"]

BY_USER = """\
name: imu-by-user
format: csv
rate_hz: 100
csv:
  files:
    imu:
      pattern: '(?P<terrain>[a-z]+)_(?P<user>[a-z]+)_(?P<run>\\d+)\\.csv'
      time: {column: t, unit: s}
channels:
  imu:
    from: {file: imu}
    fields:
      linear_acceleration.z: {column: az}
terrain: {group: terrain}
"""


def _write(tmp_path: Path, text: str, name: str = "p.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _edited(tmp_path: Path, base: str, edit: Any) -> Path:
    raw = yaml.safe_load(base)
    edit(raw)
    return _write(tmp_path, yaml.safe_dump(raw, sort_keys=False))


def test_committed_reference_equals_the_generated_one() -> None:
    committed = (ROOT / "docs" / "profiles.md").read_text()
    assert committed == reference(), "regenerate: python -m terrainlog.profiles > docs/profiles.md"


def test_the_generator_runs_as_a_module() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "terrainlog.profiles"], capture_output=True, text=True, check=True
    )
    assert out.stdout == reference()


def test_every_declared_key_is_documented_with_type_and_default() -> None:
    page = reference()
    for sec in SECTIONS.values():
        assert f"## `{sec.path}`" in page
        for key in sec.keys:
            assert f"| `{key.name}` | {key.type_text} | {key.default_text} |" in page


def test_an_undeclared_key_is_refused_wherever_it_sits(tmp_path: Path) -> None:
    path = _edited(
        tmp_path, HUSKY.read_text(), lambda r: r["csv"]["files"]["imu"]["time"].update(zone="utc")
    )
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert info.value.field == "csv.files.imu.time.zone"
    assert "expected one of: column, unit" in info.value.problem


def test_check_reports_every_problem_at_once(tmp_path: Path) -> None:
    def edit(r: dict[str, Any]) -> None:
        r["colour"] = "red"
        r["rate_hz"] = -1
        r["csv"]["files"]["imu"]["time"]["unit"] = "fortnight"
        r["channels"]["imu"]["fields"]["linear_acceleration.x"]["unit"] = "deg"
        r["channels"]["imu"]["fields"]["linear_acceleration.y"]["scale"] = "big"
        r["timestamps"] = {"duplicates": "average"}

    path = _edited(tmp_path, HUSKY.read_text(), edit)
    with pytest.raises(CollectedProfileError) as info:
        load_profile(path)
    fields = [p.field for p in info.value.problems]
    assert sorted(fields) == sorted(
        [
            "colour",
            "rate_hz",
            "csv.files.imu.time.unit",
            "channels.imu.fields.linear_acceleration.x.unit",
            "channels.imu.fields.linear_acceleration.y.scale",
            "timestamps.duplicates",
        ]
    )
    text = str(info.value)
    assert text.startswith(f"{path}: 6 problems:")
    assert all(f"  {f}: " in text for f in fields)


NON_FINITE = [
    ("rate_hz", lambda r, v: r.update(rate_hz=v)),
    ("timestamps.max_jump_s", lambda r, v: r.update(timestamps={"max_jump_s": v})),
    ("resample.gap_periods", lambda r, v: r.update(resample={"gap_periods": v})),
    ("constants.wheel_radius_m", lambda r, v: r["constants"].update(wheel_radius_m=v)),
    (
        "channels.imu.fields.linear_acceleration.x.offset",
        lambda r, v: r["channels"]["imu"]["fields"]["linear_acceleration.x"].update(offset=v),
    ),
    (
        "channels.wheels.max_rate_ratio",
        lambda r, v: r["channels"]["wheels"].update(max_rate_ratio=v),
    ),
    ("segments[1].length_s", lambda r, v: r["segments"][1].update(length_s=v)),
]


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
@pytest.mark.parametrize(("field", "edit"), NON_FINITE, ids=[f for f, _ in NON_FINITE])
def test_nan_and_inf_are_refused_in_every_numeric_field(
    tmp_path: Path, field: str, edit: Any, value: str
) -> None:
    number = yaml.safe_load(value)
    path = _edited(tmp_path, HUSKY.read_text(), lambda r: edit(r, number))
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert info.value.field == field
    assert "expected a finite number" in info.value.problem
    assert str(path) in str(info.value)


def test_a_profile_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes(HUSKY.read_text().replace("Husky A200", "Husky Été").encode("latin-1"))
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert str(path) in str(info.value)
    assert "not UTF-8" in info.value.problem and "0xc9" in info.value.problem


def test_a_folder_is_not_a_profile(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="not a regular file"):
        load_profile(tmp_path)


def test_file_name_groups_become_meta_and_terrain(tmp_path: Path) -> None:
    profile = load_profile(_write(tmp_path, BY_USER))
    assert profile.meta_groups == ("user",)
    assert profile.terrain.group == "terrain"


def test_a_listed_meta_makes_an_unused_group_an_error(tmp_path: Path) -> None:
    text = BY_USER.replace("terrain: {group: terrain}\n", "").replace(
        "channels:", "  meta: [user]\nchannels:"
    )
    path = _write(tmp_path, text)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert info.value.field == "csv.files.imu.pattern"
    assert "named group 'terrain' is used by nothing" in info.value.problem
    assert str(path) in str(info.value)


def test_meta_and_terrain_groups_must_exist(tmp_path: Path) -> None:
    text = BY_USER.replace("{group: terrain}", "{group: surface}").replace(
        "channels:", "  meta: [user, shoe]\nchannels:"
    )
    with pytest.raises(CollectedProfileError) as info:
        load_profile(_write(tmp_path, text))
    problems = {p.field: p.problem for p in info.value.problems}
    assert "'shoe' is not a named group" in problems["csv.meta"]
    assert "no csv file pattern has a group named 'surface'" in problems["terrain.group"]
    # and the terrain group, now unused, is named too
    assert "named group 'terrain' is used by nothing" in problems["csv.files.imu.pattern"]


def test_every_file_pattern_names_the_same_groups(tmp_path: Path) -> None:
    def edit(r: dict[str, Any]) -> None:
        r["csv"]["files"]["imu"]["pattern"] = r"imu_(?P<user>[a-z]+)_(?P<run>\d+)\.csv"

    with pytest.raises(ProfileError) as info:
        load_profile(_edited(tmp_path, HUSKY.read_text(), edit))
    assert info.value.field == "csv.files.pro.pattern"
    assert "differ from those of csv.files.imu.pattern" in info.value.problem


@pytest.mark.parametrize("pattern", [r"(?P<run>(\d+)+)\.csv", r"(?P<run>(?:a|b*)*)x\.csv"])
def test_a_pattern_that_backtracks_in_python_matches_in_linear_time(
    tmp_path: Path, pattern: str
) -> None:
    """Repeated repetition was refused while Python's re matched the patterns; RE2 matches
    them without backtracking, so they are valid and a long name that fails is cheap."""
    path = _edited(
        tmp_path, HUSKY.read_text(), lambda r: r["csv"]["files"]["imu"].update(pattern=pattern)
    )
    compiled = load_profile(path).csv_files["imu"].pattern
    assert compiled.fullmatch("1" * 4000 + "!") is None  # 2**4000 steps for a backtracker
    assert compiled.fullmatch("ab" * 2000 + "!") is None


def test_the_reference_example_is_a_valid_profile(tmp_path: Path) -> None:
    page = reference()
    example = page.split("```yaml\n", 1)[1].split("```", 1)[0]
    profile = load_profile(_write(tmp_path, example))
    assert profile.meta_groups == ("user",)
    assert profile.terrain.group == "terrain"
