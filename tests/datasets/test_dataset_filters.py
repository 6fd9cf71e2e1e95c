"""Filter expressions: parsing by hand, canonical text, and the rules for missing values."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from terrainlog.datasets.filters import apply_filters, parse_filter
from terrainlog.datasets.model import DatasetError

ROUND_TRIP = [
    ("purity>=0.9", "purity >= 0.9"),
    ("robot==husky-a200", "robot == husky-a200"),
    ("terrain in {snow,asphalt}", "terrain in {asphalt, snow}"),
    ("name  not   in {MIXED/00}", "name not in {MIXED/00}"),
    ("label!=", "label !="),
    ("label != ''", "label !="),
    ("duration>2", "duration > 2"),
    ("channels has imu", "channels has imu"),
    ("attr.softness<0.5", "attr.softness < 0.5"),
    ("param.length_m==0.3", "param.length_m == 0.3"),
    ("author == 'Ann Smith'", 'author == "Ann Smith"'),
    ("samples in {256, 512}", "samples in {256, 512}"),
]


@pytest.mark.parametrize(("text", "canonical"), ROUND_TRIP)
def test_filters_have_a_canonical_text_that_parses_back(text: str, canonical: str) -> None:
    parsed = parse_filter(text)
    assert str(parsed) == canonical
    assert parse_filter(str(parsed)) == parsed


BAD = [
    ("purity", "expected FIELD OP VALUE"),
    ("colour == red", "unknown field 'colour'"),
    ("__import__('os').system('true') == 1", "expected FIELD OP VALUE"),
    ("purity >== 0.9", "unknown operator"),
    ("purity >= high", "needs a number"),
    ("purity == high", "expected a number"),
    ("robot > husky", "compares numbers"),
    ("terrain in snow", "needs a set"),
    ("terrain in {}", "the set is empty"),
    ("terrain in {'snow, ice}", "quote is not closed"),
    ("robot has husky", "`has` is for list fields"),
    ("channels == imu", "channels takes `has`"),
    ("name == two words", "quote values with spaces"),
]


@pytest.mark.parametrize(("text", "problem"), BAD)
def test_bad_filters_say_what_is_wrong(text: str, problem: str) -> None:
    with pytest.raises(DatasetError, match="filter .*") as info:
        parse_filter(text)
    assert problem in str(info.value)


@pytest.fixture
def frame() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "label": ["snow", None, "ice", "snow"],
            "purity": [1.0, 0.5, float("nan"), 0.95],
            "robot": ["husky-a200", "husky-a200", "other", "other"],
            "log_channels": [["imu", "wheels"], ["wheels"], ["imu"], None],
            "attributes": [json.dumps({"softness": 0.2}), None, json.dumps({"softness": 0.8}), ""],
            "params": [json.dumps({"length_m": 0.3})] * 4,
        }
    )


def keep(frame: pd.DataFrame, *texts: str) -> list[int]:
    mask = apply_filters(frame, [parse_filter(t) for t in texts])
    return [i for i, k in enumerate(mask) if k]


def test_filters_on_rows_with_missing_values(frame: pd.DataFrame) -> None:
    assert keep(frame, "label == snow") == [0, 3]
    assert keep(frame, "label != snow") == [1, 2]  # a missing label is not snow
    assert keep(frame, "label !=") == [0, 2, 3]
    assert keep(frame, "label ==") == [1]
    assert keep(frame, "label in {ice, snow}") == [0, 2, 3]
    assert keep(frame, "label not in {ice}") == [0, 1, 3]
    assert keep(frame, "purity >= 0.9") == [0, 3]  # NaN never compares
    assert keep(frame, "purity != 1") == [1, 2, 3]
    assert keep(frame, "purity >= 0.9", "robot == other") == [3]
    assert keep(frame, "channels has imu") == [0, 2]
    assert keep(frame, "attr.softness < 0.5") == [0]
    assert keep(frame, "attr.softness != 0.2") == [1, 2, 3]
    assert keep(frame, "param.length_m == 0.3") == [0, 1, 2, 3]
    assert keep(frame, "param.length_m in {0.3}") == [0, 1, 2, 3]
    assert keep(frame) == [0, 1, 2, 3]
