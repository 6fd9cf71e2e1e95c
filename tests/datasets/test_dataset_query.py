"""The datasets and tags tables are plain Delta tables: DuckDB and Polars read them."""

from __future__ import annotations

from pathlib import Path

from dataset_helpers import dataset_cli, sample_store


def test_duckdb_and_polars_read_the_datasets_table(tmp_path: Path) -> None:
    import duckdb
    import polars as pl
    from deltalake import DeltaTable

    root = sample_store(tmp_path)
    windows = ["--segments", "window", "--filter", "channels has imu", "--store", root]
    assert dataset_cli("create", "win", *windows) == 0
    assert dataset_cli("create", "win", *windows, "--folds", "3") == 0
    assert dataset_cli("tag", "win@2", "paper", "--store", root) == 0

    frame = pl.read_delta(str(root / "tables" / "datasets"))
    assert frame.sort("version")["version"].to_list() == [1, 2]
    assert frame["folds"].sort().to_list() == [3, 5]
    labels = frame.explode("label_counts").unnest("label_counts")
    assert set(labels["label"]) == {"asphalt", "flooring", "ice", "sandy_loam", "snow"}
    tags = pl.read_delta(str(root / "tables" / "dataset_tags"))
    assert tags.select("name", "tag", "version").rows() == [("win", "paper", 2)]

    datasets = DeltaTable(str(root / "tables" / "datasets")).to_pyarrow_dataset()  # noqa: F841
    rows = duckdb.sql(
        "SELECT name, version, segments, labels_version, index_sha256 FROM datasets "
        "ORDER BY version"
    ).fetchall()
    assert [(r[0], r[1]) for r in rows] == [("win", 1), ("win", 2)]
    assert rows[0][2] == rows[1][2] and rows[0][3] == 0 and len(rows[0][4]) == 64
