"""Polars and DuckDB read the labels table directly: current labels per terrain."""

from __future__ import annotations

from pathlib import Path

import duckdb
import polars as pl
import pytest
from deltalake import DeltaTable
from labelsupport import sample_store, segment_ids

from terrainlog.labels import LabelEvent, append_events, current_labels, label_counts
from terrainlog.store import Store

# The `latest` rule in SQL: per segment, the newest human or source event; clears drop out.
CURRENT_LABEL_COUNTS = """
WITH ranked AS (
    SELECT label, row_number() OVER (
        PARTITION BY segment_id ORDER BY time DESC, event_id DESC) AS rank
    FROM events
    WHERE origin IN ('human', 'source')
)
SELECT label, count(*) AS segments FROM ranked
WHERE rank = 1 AND label IS NOT NULL
GROUP BY label ORDER BY segments DESC, label
"""


@pytest.fixture
def store(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Store:
    store = Store.open(sample_store(tmp_path_factory, tmp_path))
    a, b, c, d = segment_ids(store.root)[:4]
    append_events(
        store,
        [
            LabelEvent(a, "gravel", "ana"),
            LabelEvent(b, "gravel", "ana"),
            LabelEvent(b, None, "ben"),
            LabelEvent(c, "mud", "net", origin="model:run-1"),
            LabelEvent(d, "ice", "ana"),
        ],
    )
    return store


def expected(store: Store) -> list[tuple[str, int]]:
    return label_counts(current_labels(store))


def test_polars_counts_current_labels_per_terrain(store: Store) -> None:
    events = pl.read_delta(str(store.root / "tables" / "labels"))
    counts = (
        events.filter(pl.col("origin").is_in(["human", "source"]))
        .sort(["time", "event_id"])
        .group_by("segment_id")
        .agg(pl.col("label").last())
        .drop_nulls("label")
        .group_by("label")
        .len()
        .sort(["len", "label"], descending=[True, False])
    )
    assert list(counts.iter_rows()) == expected(store)
    assert ("gravel", 1) in expected(store)


def test_duckdb_counts_current_labels_per_terrain(store: Store) -> None:
    events = DeltaTable(str(store.root / "tables" / "labels")).to_pyarrow_dataset()
    counts = duckdb.sql(CURRENT_LABEL_COUNTS).fetchall()
    assert counts == expected(store)
    assert events.count_rows() == 959 + 5
