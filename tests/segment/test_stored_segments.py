"""Segments of real BorealTC runs: patch lengths, labels, `terrainlog segment`, reading back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import check_patches, ingest_cli, read_store_logs, snapshot

from terrainlog.cli import main
from terrainlog.normalized import NormalizedLog
from terrainlog.segment.reader import SegmentReader
from terrainlog.store import Store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import SAMPLE

    root = tmp_path_factory.mktemp("seg") / "store"
    assert ingest_cli(str(SAMPLE), "--profile", "husky-borealtc", "--store", str(root)) == 0
    return root


def test_patches_of_the_sample_are_0_3_m(store: Path) -> None:
    assert check_patches(store) == 6


def test_patch_distance_is_the_mean_wheel_speed_integrated(store: Path, sample_dir: Path) -> None:
    pro = pd.read_csv(sample_dir / "SNOW" / "pro_00.csv")
    t = pro.time.to_numpy()
    speed = np.abs((pro.velL + pro.velR).to_numpy() / 2)
    row = next(r for r in read_store_logs(store) if r["name"] == "SNOW/00")
    with NormalizedLog(Store.open(store).objects.path_of(row["object_sha256"])) as log:
        distance = log.read("travel", ["distance"]).values[0]
    # Trapezoidal integral of the source speed: the 100 Hz clock integrates the same ramps.
    expected = float(np.sum((speed[1:] + speed[:-1]) / 2 * np.diff(t)))
    assert distance[-1] == pytest.approx(expected, rel=0.01)


def test_mixed_patches_carry_the_per_row_labels(store: Path) -> None:
    row = next(r for r in read_store_logs(store) if r["name"] == "MIXED/00")
    seg = Store.open(store).segments_table().to_pandas()
    patches = seg[(seg.log_id == row["log_id"]) & (seg.kind == "patch")]
    assert set(patches.label.dropna()) == {"asphalt", "flooring", "snow"}
    assert patches.label.isna().any()  # where the rows are blank
    assert (patches.purity.dropna() == 1.0).mean() > 0.9
    boundaries = patches[patches.label.notna() & (patches.purity < 1.0)]
    assert len(boundaries) > 0 and (boundaries.purity >= 0.5).all()
    # Whole-run logs are labelled from their folder with purity 1.
    ice = next(r for r in read_store_logs(store) if r["name"] == "ICE/11")
    ice_rows = seg[seg.log_id == ice["log_id"]]
    assert (ice_rows.label == "ice").all() and (ice_rows.purity == 1.0).all()


def test_the_mcap_carries_the_ingest_time_segments(store: Path) -> None:
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    s = Store.open(store)
    row = next(r for r in read_store_logs(store) if r["name"] == "ASPHALT/02")
    table = s.segments_table().to_pandas()
    wanted = set(table[table.log_id == row["log_id"]].segment_id)
    with s.objects.path_of(row["object_sha256"]).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        found = set()
        for schema, _c, m in reader.iter_messages(topics=["/terrainlog/segments"]):
            assert schema is not None
            ts = get_typestore(Stores.EMPTY)
            ts.register(get_types_from_msg(schema.data.decode(), schema.name))
            found.add(ts.deserialize_cdr(m.data, schema.name).segment_id)
    assert found == wanted and wanted


def test_segment_command_adds_without_rewriting_objects(
    tmp_path: Path, sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "store"
    assert (
        ingest_cli(str(sample_dir / "SNOW"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    objects = snapshot(root / "objects")
    before = len(Store.open(root).segments_table())
    args = [
        "segment",
        "--store",
        str(root),
        "--kind",
        "window",
        "--param",
        "length_s=1.0",
        "--param",
        "stride_s=1.0",
    ]
    assert main(args) == 0
    assert "23 segments, 23 new" in capsys.readouterr().out
    assert main(args) == 0  # the same segmentation again adds nothing
    assert "23 segments, 0 new" in capsys.readouterr().out
    assert len(Store.open(root).segments_table()) == before + 23
    assert snapshot(root / "objects") == objects
    assert main(["segments", "--store", str(root), "--kind", "window", "--json"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert {json.loads(r["params"])["length_s"] for r in rows} == {1.0, 2.56}


@pytest.mark.parametrize(
    ("params", "problem"),
    [
        (["--kind", "window", "--param", "length_s=60"], "is longer than the log"),
        (["--kind", "patch", "--param", "length_m=0"], "length_m: must be positive"),
        (["--kind", "contact"], "needs fields '<leg>.force.z' of channel wrench"),
        (["--kind", "window", "--param", "width"], "expected KEY=VALUE"),
    ],
)
def test_segment_command_bad_parameters(
    tmp_path: Path,
    sample_dir: Path,
    params: list[str],
    problem: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    root = tmp_path / "store"
    assert (
        ingest_cli(str(sample_dir / "SNOW"), "--profile", "husky-borealtc", "--store", str(root))
        == 0
    )
    before = snapshot(root)
    assert main(["segment", "--store", str(root), *params]) == 1
    assert problem in capsys.readouterr().err
    assert snapshot(root) == before


def test_segment_reader_returns_channel_arrays(store: Path) -> None:
    s = Store.open(store)
    row = next(r for r in read_store_logs(store) if r["name"] == "FLOORING/01")
    seg = s.segments_table().to_pandas()
    windows = seg[(seg.log_id == row["log_id"]) & (seg.kind == "window")].to_dict("records")
    reader = SegmentReader(s)
    with NormalizedLog(s.objects.path_of(row["object_sha256"])) as log:
        imu = log.read("imu")
        wheels = log.read("wheels", ["left.current"])
    for w in windows:
        out = reader.read(w, {"imu": None, "wheels": ["left.current"]})
        a, b = w["start_index"], w["end_index"]
        assert out.values.shape == (7, b - a)
        assert out.fields[0] == "imu/angular_velocity.x" and out.fields[-1] == "wheels/left.current"
        np.testing.assert_array_equal(out.values[:6], imu.values[:, a:b])
        np.testing.assert_array_equal(out.values[6], wheels.values[0, a:b])
    step = reader.read(windows[2], {"wheels": None}, context=50, resample_to=69)
    assert step.values.shape == (4, 69) and step.times_ns.shape == (69,)
    assert step.times_ns[0] == windows[2]["start_ns"] - 50 * 10**7
    with pytest.raises(Exception, match="has no channel 'gnss'"):
        reader.read(windows[0], {"gnss": None})
