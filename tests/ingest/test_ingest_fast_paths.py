"""The fast paths of ingest (issue 12): block-wise pyarrow CSV reading against the pandas path,
staged copies rather than links, the batch sync, and the choice of --jobs."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from terrainlog.errors import SourceError
from terrainlog.ingest import run
from terrainlog.ingest.readers import csv as csv_reader
from terrainlog.ingest.readers import csv_blocks
from terrainlog.ingest.run import choose_jobs, ingest
from terrainlog.ingest.sources import discover
from terrainlog.profiles import load_profile
from terrainlog.store import Store, hash_file, stage_copy, sync_filesystem

PROFILE = "husky-borealtc"


def _both_paths(path: Path, role: str, spill: Path) -> tuple[csv_blocks.FileRead, ...]:
    profile = load_profile(PROFILE)
    spec = profile.csv_files[role]
    (spill / "a").mkdir(exist_ok=True)
    (spill / "b").mkdir(exist_ok=True)
    fast = csv_blocks.read_blocks(path, spec, profile, spill / "a")
    slow = csv_reader._read_frame(path, spec, profile, spill / "b")
    return fast, slow


def _assert_same(fast: csv_blocks.FileRead, slow: csv_blocks.FileRead) -> None:
    assert fast.series.keys() == slow.series.keys()
    for name, series in fast.series.items():
        other = slow.series[name]
        assert np.array_equal(series.t_ns, other.t_ns)
        # pyarrow rounds decimal text correctly; pandas' default parser may be 1 ulp off
        np.testing.assert_allclose(
            np.asarray(series.values), np.asarray(other.values), rtol=1e-15, atol=0
        )
    assert (fast.labels is None) == (slow.labels is None)
    if fast.labels is not None and slow.labels is not None:
        assert np.array_equal(fast.labels[1], slow.labels[1])
        assert fast.labels[2] == slow.labels[2]


def test_block_reader_reads_what_pandas_reads(sample_dir: Path, tmp_path: Path) -> None:
    files = sorted(sample_dir.rglob("*.csv"))
    assert files
    for path in files:
        role = "pro" if path.name.startswith("pro") else "imu"
        _assert_same(*_both_paths(path, role, tmp_path))


def _long_pro_file(sample_dir: Path, out: Path, copies: int) -> Path:
    """A pro_ file repeated `copies` times with increasing times (many pyarrow blocks)."""
    source = next(sample_dir.rglob("pro_*.csv"))
    header, *rows = source.read_text().splitlines()
    step = float(rows[1].split(",")[0]) - float(rows[0].split(",")[0])
    lines = [header]
    t = 0.0
    for _ in range(copies):
        for row in rows:
            lines.append(",".join([repr(t), *row.split(",")[1:]]))
            t += step
    out.write_text("\n".join(lines) + "\n")
    return out


def test_many_blocks_match_and_a_late_bad_value_is_named(
    sample_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(csv_blocks, "BLOCK_BYTES", 4096)  # a small file in many blocks
    path = _long_pro_file(sample_dir, tmp_path / "pro_00.csv", 20)
    fast, slow = _both_paths(path, "pro", tmp_path)
    assert len(fast.series["wheels"]) > 1000
    _assert_same(fast, slow)

    lines = path.read_text().splitlines()
    bad_line = len(lines) - 5  # 1-based line number of the line we spoil
    cells = lines[bad_line - 1].split(",")
    cells[3] = "fast"
    lines[bad_line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    profile = load_profile(PROFILE)
    with pytest.raises(csv_blocks.NotFast):
        csv_blocks.read_blocks(path, profile.csv_files["pro"], profile, tmp_path / "a")
    with pytest.raises(SourceError) as caught:
        csv_reader._read_file(path, profile.csv_files["pro"], profile, tmp_path / "b")
    assert str(path) in str(caught.value)
    assert f"line {bad_line} holds 'fast'" in str(caught.value)
    assert "'velL'" in str(caught.value)


def test_ragged_and_headless_files_take_the_slow_path_and_name_the_file(
    sample_dir: Path, tmp_path: Path
) -> None:
    profile = load_profile(PROFILE)
    spec = profile.csv_files["pro"]
    ragged = tmp_path / "pro_01.csv"
    ragged.write_text("time,curL,curR,velL,velR\n0.0,1,1,0,0\n0.1,1,1,0,0,7,8\n")
    header_only = tmp_path / "pro_02.csv"
    header_only.write_text("time,curL,curR,velL,velR\n")
    for path in (ragged, header_only):
        with pytest.raises(SourceError) as caught:
            csv_reader._read_file(path, spec, profile, tmp_path)
        assert str(path) in str(caught.value)


def test_ingest_stages_copies_not_links_and_syncs(sample_dir: Path, tmp_path: Path) -> None:
    src = tmp_path / "ICE"
    shutil.copytree(sample_dir / "ICE", src)
    profile = load_profile(PROFILE)
    logs = discover([src], profile)
    store = Store.open(tmp_path / "store", create=True)
    outcomes = ingest(store, logs, profile, jobs=None)  # auto: in-process for one log
    assert all(o.status == "ingested" for o in outcomes), outcomes
    for path in sorted(src.glob("*.csv")):
        sha, size = hash_file(path)
        placed = store.objects.path_of(sha)
        assert placed.stat().st_size == size
        assert not placed.samefile(path)  # the user's file is not the object
        assert path.stat().st_nlink == 1 and os.access(path, os.W_OK)
    sync_filesystem(store.root)  # callable on the store's filesystem without error


def test_stage_copy_is_byte_identical(sample_dir: Path, tmp_path: Path) -> None:
    source = next(sample_dir.rglob("imu_*.csv"))
    kind = stage_copy(source, tmp_path / "copy")
    assert kind in ("reflink", "kernel", "copy")
    assert hash_file(tmp_path / "copy") == hash_file(source)
    assert (tmp_path / "copy").stat().st_ino != source.stat().st_ino


def test_jobs_from_the_work_and_the_cores(
    sample_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    profile = load_profile(PROFILE)
    logs = discover([sample_dir], profile)
    assert len(logs) > 2
    assert choose_jobs(logs[:1], cores=16) == 1  # one log: in-process
    assert choose_jobs(logs, cores=2) == 1  # a few small logs do not pay for a worker
    assert choose_jobs(logs, cores=16) == 1
    assert choose_jobs(logs, 3) == 3  # asked for: as asked, capped at the logs
    assert choose_jobs(logs, 99) == len(logs)
    big = [f for log in logs for f in log.files()]
    per_worker = max(f.stat().st_size for f in big)
    monkeypatch.setattr(run, "BYTES_PER_WORKER", per_worker)  # as if each log were big
    assert 1 < choose_jobs(logs, cores=4) <= 4
    assert choose_jobs(logs, cores=2) == 2  # big logs on two cores: two workers
    assert choose_jobs(logs, cores=1) == 1
