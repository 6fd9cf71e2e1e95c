"""CSV file names without a trial number: a pattern without a `run` group makes every file a
run of its own, named after the file's stem, and a real ingest of such files works."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from terrainlog.cli import main
from terrainlog.errors import ProfileError
from terrainlog.ingest import discover, ingest
from terrainlog.profiles import load_profile
from terrainlog.profiles.keys import reference
from terrainlog.store import Store

PROFILE = """\
name: imu-no-trials
format: csv
rate_hz: 50
csv:
  files:
    imu:
      pattern: '(?P<terrain>[a-z]+)_(?P<user>[a-z]+)\\.csv'
      time: {column: t, unit: s}
channels:
  imu:
    from: {file: imu}
    required: true
    fields:
      linear_acceleration.x: {column: ax, unit: m/s^2}
      linear_acceleration.y: {column: ay, unit: m/s^2}
      linear_acceleration.z: {column: az, unit: m/s^2}
terrain: {group: terrain}
segments:
  - kind: window
    length_s: 1.0
    stride_s: 1.0
"""

FILES = ("grass_alice.csv", "grass_bob.csv", "sand_alice.csv")


def _write_run(path: Path, seed: int, rows: int = 150) -> None:
    rng = np.random.default_rng(seed)
    pd.DataFrame(
        {
            "t": np.arange(rows) / 50,
            "ax": rng.normal(0, 0.2, rows),
            "ay": rng.normal(0, 0.2, rows),
            "az": 9.81 + rng.normal(0, 0.2, rows),
        }
    ).to_csv(path, index=False)


def test_profile_check_accepts_a_pattern_without_a_run_group(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(PROFILE)
    assert main(["profile", "check", str(path)]) == 0
    assert "valid profile imu-no-trials" in capsys.readouterr().out
    assert load_profile(path).meta_groups == ("user",)
    page = reference()
    assert "without one, the run is the file's stem" in page
    assert "makes every file a run of its own, named after the file's stem" in page


def test_ingest_of_files_without_a_trial_number(tmp_path: Path) -> None:
    data = tmp_path / "walks"
    data.mkdir()
    for seed, name in enumerate(FILES):
        _write_run(data / name, seed)
    (tmp_path / "p.yaml").write_text(PROFILE)
    profile = load_profile(tmp_path / "p.yaml")
    found = discover([data], profile)
    assert [log.name for log in found] == [
        "walks/grass_alice",
        "walks/grass_bob",
        "walks/sand_alice",
    ]
    assert [log.groups["run"] for log in found] == ["grass_alice", "grass_bob", "sand_alice"]

    store = Store.open(tmp_path / "store", create=True)
    outcomes = ingest(store, found, profile)
    assert [o.status for o in outcomes] == ["ingested"] * 3, [o.error for o in outcomes]
    logs = store.logs.read().to_pylist()
    by_name = {row["name"]: row for row in logs}
    assert sorted(by_name) == [f"walks/{Path(n).stem}" for n in FILES]
    assert by_name["walks/sand_alice"]["terrain"] == "sand"
    assert dict(by_name["walks/grass_bob"]["meta"]) == {"user": "bob"}  # no meta.run
    segments = store.segments.read().to_pylist()
    assert {s["log_id"] for s in segments} == {row["log_id"] for row in logs}

    again = ingest(store, discover([data / "grass_bob.csv"], profile), profile)
    assert [o.status for o in again] == ["unchanged"]


def test_several_file_roles_without_a_run_group_are_refused(tmp_path: Path) -> None:
    text = PROFILE.replace(
        "      time: {column: t, unit: s}\n",
        "      time: {column: t, unit: s}\n"
        "    wheels:\n"
        "      pattern: '(?P<terrain>[a-z]+)_(?P<user>[a-z]+)_wheels\\.csv'\n",
        1,
    )
    path = tmp_path / "two.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as caught:
        load_profile(path)
    message = str(caught.value)
    assert "csv.files.imu.pattern: 2 file roles (imu, wheels) but no named group" in message
    assert "add (?P<run>...) around the part of the names that a run's files share" in message


def test_an_unused_group_without_a_run_group_suggests_naming_it_run(tmp_path: Path) -> None:
    text = PROFILE.replace("(?P<user>[a-z]+)\\.csv", "(?P<user>[a-z]+)_(?P<trial>\\d+)\\.csv")
    text = text.replace(
        "      time: {column: t, unit: s}\n", "      time: {column: t, unit: s}\n  meta: [user]\n"
    )
    path = tmp_path / "trial.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError, match=r"named group 'trial' is used by nothing.*name it "):
        load_profile(path)
