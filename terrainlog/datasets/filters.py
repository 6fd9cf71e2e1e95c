"""Dataset filters: `FIELD OP VALUE` expressions, parsed by hand (never evaluated as code).

    purity >= 0.9            robot == husky-a200        terrain in {asphalt, snow}
    label !=                 duration > 2               name not in {MIXED/00}
    channels has imu         attr.softness < 0.5        param.length_m == 0.3

Operators: `==`, `!=`, `<`, `<=`, `>`, `>=` (numbers only), `in` / `not in` with a set
`{a, b, ...}`, and `has` (for the list field `channels`). A value is a number, a bare word
or a quoted string; an empty value means "missing", so `label !=` keeps labelled segments.
A missing value never equals, is never in a set and never compares, so `!=` and `not in` keep
it. Fields (segment, its log, and the event that decided its label):

| field | meaning |
|---|---|
| label, origin, author, confidence | the resolved label and its deciding event |
| source_label, purity | the label the source gave the segment and its purity |
| member | the leg or foot of a contact segment (empty for others) |
| log, name, robot, profile, terrain | the log's id, name, robot, profile and folder terrain |
| duration, distance, samples | the segment's seconds, metres travelled and clock samples |
| rate | the log's clock rate in Hz |
| channels | the log's channels (`channels has imu`) |
| attr.NAME | an attribute of the deciding label event (its JSON `attributes`) |
| param.NAME | a parameter of the segmentation (`param.length_m == 0.3`) |
| meta.NAME | log metadata: a named group of the file patterns (`meta.user == alice`) |

A log without the metadata key has a missing value there, so `meta.user == alice` and
`meta.user in {...}` leave it out.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from terrainlog.datasets.model import DatasetError

__all__ = ["FIELDS", "OPERATORS", "Filter", "apply_filters", "parse_filter", "telling_filters"]

STR, NUM, LIST, DYN = "text", "number", "list", "json"

# filter field: (side-table column, type)
FIELDS: dict[str, tuple[str, str]] = {
    "label": ("label", STR),
    "origin": ("label_origin", STR),
    "author": ("label_author", STR),
    "confidence": ("label_confidence", NUM),
    "source_label": ("source_label", STR),
    "purity": ("purity", NUM),
    "member": ("member", STR),
    "log": ("log_id", STR),
    "name": ("log_name", STR),
    "robot": ("robot", STR),
    "profile": ("profile", STR),
    "terrain": ("terrain", STR),
    "duration": ("duration_s", NUM),
    "distance": ("distance_m", NUM),
    "samples": ("samples", NUM),
    "rate": ("log_rate_hz", NUM),
    "channels": ("log_channels", LIST),
}
# JSON columns, and the logs' metadata (a dict per row)
PREFIXED = {"attr.": "attributes", "param.": "params", "meta.": "log_meta"}
OPERATORS = ("==", "!=", "<=", ">=", "<", ">", "not in", "in", "has")
ORDERING = ("<=", ">=", "<", ">")

_EXPR = re.compile(
    r"\s*(?P<field>[A-Za-z_][A-Za-z0-9_.]*)\s*"
    r"(?P<op>==|!=|<=|>=|<|>|\bnot\s+in\b|\bin\b|\bhas\b)"
    r"\s*(?P<value>.*?)\s*$",
    re.DOTALL,
)
_BARE = re.compile(r"[^\s{},'\"]+")

Value = str | float | tuple[str, ...] | None
Bools = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Filter:
    field: str
    op: str
    value: Value

    @property
    def column(self) -> str:
        return _column_and_type(self.field)[0]

    @property
    def kind(self) -> str:
        return _column_and_type(self.field)[1]

    def __str__(self) -> str:
        """The canonical text, which parses back to an equal filter."""
        return f"{self.field} {self.op} {_render(self.value)}".rstrip()


def _column_and_type(field: str) -> tuple[str, str]:
    if field in FIELDS:
        return FIELDS[field]
    for prefix, column in PREFIXED.items():
        if field.startswith(prefix) and len(field) > len(prefix):
            return column, DYN
    raise KeyError(field)


def parse_filter(text: str) -> Filter:
    """One filter expression; a DatasetError says what is wrong with it."""
    match = _EXPR.match(text)
    if match is None:
        raise _error(text, f"expected FIELD OP VALUE with OP one of {', '.join(OPERATORS)}")
    field, op = match["field"], " ".join(match["op"].split())
    try:
        kind = _column_and_type(field)[1]
    except KeyError:
        raise _error(
            text,
            f"unknown field {field!r}; fields: {', '.join(FIELDS)}, attr.NAME, param.NAME, "
            "meta.NAME",
        ) from None
    raw = match["value"]
    if raw[:1] in ("=", "<", ">", "!"):
        raise _error(text, f"unknown operator; use one of {', '.join(OPERATORS)}")
    if op in ("in", "not in"):
        value: Value = _parse_set(text, raw)
    else:
        value = _parse_scalar(text, raw)
    _check_types(text, kind, op, value)
    return Filter(field, op, value)


def _parse_set(text: str, raw: str) -> tuple[str, ...]:
    if not (raw.startswith("{") and raw.endswith("}")):
        raise _error(text, "`in` needs a set: {a, b, ...}")
    inner = raw[1:-1].strip()
    if not inner:
        raise _error(text, "the set is empty")
    items = [_parse_scalar(text, part) for part in _split_items(text, inner)]
    if any(item is None for item in items):
        raise _error(text, "a set item is empty")
    return tuple(sorted({str(item) for item in items}))


def _split_items(text: str, inner: str) -> list[str]:
    items, current, quote = [], "", ""
    for char in inner:
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == ",":
            items.append(current)
            current = ""
            continue
        current += char
    if quote:
        raise _error(text, "a quote is not closed")
    return [*items, current]


def _parse_scalar(text: str, raw: str) -> str | None:
    raw = raw.strip()
    if not raw:
        return None
    if raw[0] in "'\"":
        if len(raw) < 2 or raw[-1] != raw[0] or raw[0] in raw[1:-1]:
            raise _error(text, f"bad quoted value {raw}")
        return raw[1:-1] or None
    if not _BARE.fullmatch(raw):
        raise _error(text, f"value {raw!r}: quote values with spaces, commas or braces")
    return raw


def _check_types(text: str, kind: str, op: str, value: Value) -> None:
    if op == "has" and kind != LIST:
        raise _error(text, "`has` is for list fields (channels)")
    if kind == LIST and op != "has":
        raise _error(text, "channels takes `has`, e.g. channels has imu")
    if op == "has" and value is None:
        raise _error(text, "`has` needs a value")
    if op in ORDERING and kind == STR:
        raise _error(text, f"{op} compares numbers; this field holds text")
    if op in ORDERING and (value is None or _number(value) is None):
        raise _error(text, f"{op} needs a number, got {value!r}")
    scalar = op not in ("in", "not in") and value is not None
    if kind == NUM and scalar and _number(value) is None:
        raise _error(text, f"expected a number, got {value!r}")


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float):
        return float(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _render(value: Value) -> str:
    if value is None:
        return ""
    if isinstance(value, tuple):
        return "{" + ", ".join(_render(v) for v in value) + "}"
    text = str(value)
    if _BARE.fullmatch(text):
        return text
    return f"'{text}'" if '"' in text else f'"{text}"'


def telling_filters(params: Sequence[str], order: Sequence[str] = ()) -> list[list[str]]:
    """For each segmentation (its params JSON), the `param.NAME == VALUE` filters that keep
    it and no other: one parameter that tells them all apart where there is one (the first
    in `order`, a spec's own field order, then by name), else a few, added in that order
    until only it is left."""
    specs = [_params_dict(text) for text in params]
    keys = sorted({k for spec in specs for k in spec}, key=lambda k: (_rank(order, k), k))
    shown = [{k: _text(v) for k, v in spec.items()} for spec in specs]
    differing = [k for k in keys if len({row.get(k) for row in shown}) > 1]
    for key in differing:
        values = [row.get(key) for row in shown]
        if len(set(values)) == len(values):
            return [[_param_filter(key, value)] for value in values]
    out = []
    for i, row in enumerate(shown):
        chosen, left = [], set(range(len(shown)))
        for key in differing:
            keep = {j for j in left if shown[j].get(key) == row.get(key)}
            if keep != left:
                chosen.append(_param_filter(key, row.get(key)))
                left = keep
            if left == {i}:
                break
        out.append(chosen)
    return out


def _params_dict(text: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except (TypeError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _rank(order: Sequence[str], key: str) -> int:
    return order.index(key) if key in order else len(order)


def _param_filter(key: str, value: str | None) -> str:
    return str(Filter(f"param.{key}", "==", value))


def _error(text: str, problem: str) -> DatasetError:
    return DatasetError(f"filter {text!r}: {problem}")


# --------------------------------------------------------------------------- evaluation


def apply_filters(frame: pd.DataFrame, filters: list[Filter]) -> Bools:
    """The rows of `frame` (the side table of candidate segments) that pass every filter."""
    keep = np.ones(len(frame), dtype=bool)
    for item in filters:
        keep &= _mask(frame, item)
    return keep


def _mask(frame: pd.DataFrame, item: Filter) -> Bools:
    column = frame[item.column]
    if item.kind == LIST:
        return _has(column, str(item.value))
    if item.kind == DYN:
        key = item.field.split(".", 1)[1]
        values = [_json_get(raw, key) for raw in column]
        return np.array([_compare(v, item.op, item.value) for v in values], dtype=bool)
    if item.kind == NUM and item.op not in ("in", "not in"):
        return _numeric_mask(pd.to_numeric(column, errors="coerce").to_numpy(float), item)
    return np.array([_compare(v, item.op, item.value) for v in column], dtype=bool)


def _has(column: pd.Series[Any], wanted: str) -> Bools:
    """Which rows' lists hold `wanted`; rows of one log share one list object, so each
    distinct object is looked into once."""
    seen: dict[int, bool] = {}
    out = np.zeros(len(column), dtype=bool)
    for i, items in enumerate(column):
        key = id(items)
        if key not in seen:
            seen[key] = items is not None and wanted in list(items)
        out[i] = seen[key]
    return out


def _numeric_mask(values: npt.NDArray[np.float64], item: Filter) -> Bools:
    present = ~np.isnan(values)
    if item.value is None:
        return ~present if item.op == "==" else present
    target = float(str(item.value))
    with np.errstate(invalid="ignore"):
        compare: dict[str, Callable[[npt.NDArray[np.float64], float], Bools]] = {
            "==": np.equal,
            "!=": np.not_equal,
            "<": np.less,
            "<=": np.less_equal,
            ">": np.greater,
            ">=": np.greater_equal,
        }
        result = compare[item.op](values, target)
    return np.asarray(result | ~present if item.op == "!=" else result & present, dtype=bool)


def _json_get(raw: Any, key: str) -> Any:
    if isinstance(raw, dict):
        return raw.get(key)
    if raw is None:
        return None
    try:
        data = json.loads(raw)
    except (TypeError, ValueError):
        return None
    return data.get(key) if isinstance(data, dict) else None


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or value == ""


def _compare(value: Any, op: str, target: Value) -> bool:
    """One value against a filter, with the null rules of the module docstring."""
    if _missing(value):
        return op in ("!=", "not in") if target is not None else op == "=="
    if target is None:
        return op == "!="
    if isinstance(target, tuple):
        inside = _text(value) in target or any(_equal(value, t) for t in target)
        return inside if op == "in" else not inside
    if op in ORDERING:
        left, right = _number(value), _number(target)
        if left is None or right is None:
            return False
        return {"<": left < right, "<=": left <= right, ">": left > right, ">=": left >= right}[op]
    equal = _equal(value, target)
    return equal if op == "==" else not equal


def _equal(value: Any, target: str | float) -> bool:
    left, right = _number(value), _number(target)
    if left is not None and right is not None and not isinstance(value, str):
        return left == right
    return _text(value) == str(target)


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)
