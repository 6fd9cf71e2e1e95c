"""Exchanging labels with other tools as CSV or Parquet files.

An import file has one label event per row: `segment_id`, `label` (blank clears the label),
and optionally `author`, `origin`, `confidence`, `note`, one column per taxonomy attribute
(`softness`, …) or an `attributes` column of JSON. The columns an export adds (`class`,
`event_id`, `time`, `log_id`, …) are ignored, so an export imports again as it is. An import
is checked whole first: a file with any bad row imports nothing, and every bad row is named.
"""

from __future__ import annotations

import csv
import json
import math
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from terrainlog.labels.current import resolve
from terrainlog.labels.events import (
    LabelError,
    LabelEvent,
    commit_events,
    event_problems,
    known_segment_ids,
    read_events,
    with_segments,
)
from terrainlog.labels.taxonomy import Taxonomy, ensure_taxonomy, store_taxonomy
from terrainlog.store import Store

__all__ = [
    "FORMATS",
    "IMPORT_COLUMNS",
    "Imported",
    "export_labels",
    "file_format",
    "import_labels",
]

FORMATS = ("csv", "parquet")
REQUIRED_COLUMNS = ("segment_id", "label")
IMPORT_COLUMNS = (*REQUIRED_COLUMNS, "author", "origin", "confidence", "note", "attributes")
EVENT_COLUMNS = ("segment_id", "label", "class", "confidence", "author", "origin", "time", "note")
SEGMENT_COLUMNS = ("event_id", "log_id", "log_name", "kind", "member", "start_ns", "end_ns")
IGNORED_COLUMNS = frozenset(EVENT_COLUMNS + SEGMENT_COLUMNS) - set(IMPORT_COLUMNS)

Row = dict[str, Any]
Problem = tuple[int, str]  # row number, what is wrong


@dataclass(frozen=True)
class Imported:
    """What an import did (or, with dry_run, would do)."""

    events: int
    cleared: int
    event_ids: list[str]
    attempts: int


def file_format(path: str | Path, fmt: str | None = None) -> str:
    """`fmt`, or the format the file's suffix names."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise LabelError(f"format {fmt!r}: expected one of: {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise LabelError(f"{path}: expected a .csv or .parquet file (or give the format)")
    return suffix


def import_labels(
    store: Store,
    path: str | Path,
    *,
    author: str,
    origin: str = "human",
    dry_run: bool = False,
) -> Imported:
    """Append the label events of a CSV or Parquet file, all or none.

    `author` and `origin` apply to rows without their own. Rows are checked against the
    store's segments and taxonomy; any problem raises LabelError listing every bad row.
    """
    path = Path(path)
    taxonomy = store_taxonomy(store) if dry_run else ensure_taxonomy(store)
    columns, rows, unsplit = _read_file(path)
    column_problems = _column_problems(path, columns, taxonomy)
    if column_problems:
        raise LabelError(f"{path}: nothing imported", column_problems)
    events, found = _parse_rows(rows, taxonomy, author, origin, known_segment_ids(store))
    if unsplit or found:
        bad = sorted(unsplit + found, key=lambda p: p[0])
        rows_bad = len({number for number, _ in bad})
        raise LabelError(
            f"{path}: {rows_bad} bad rows; nothing imported",
            [f"{path.name} row {number}: {problem}" for number, problem in bad],
        )
    cleared = sum(e.label is None for e in events)
    if dry_run:
        return Imported(len(events), cleared, [], 0)
    appended = commit_events(store, events, f"labels import {path.name}")
    return Imported(len(events), cleared, appended.event_ids, appended.attempts)


def _read_file(path: Path) -> tuple[list[str], list[tuple[int, Row]], list[Problem]]:
    """The columns of a label file, its rows, each with its row number as a person sees it
    (CSV: the header is row 1; Parquet: rows count from 1), and the rows it cannot split."""
    if not path.is_file():
        raise LabelError(f"{path}: no such file")
    fmt = file_format(path)
    try:
        return _read_csv(path) if fmt == "csv" else _read_parquet(path)
    except (OSError, UnicodeDecodeError, csv.Error, pa.ArrowException) as exc:
        raise LabelError(f"{path}: cannot read it as {fmt}: {exc}") from exc


def _read_csv(path: Path) -> tuple[list[str], list[tuple[int, Row]], list[Problem]]:
    with path.open(newline="", encoding="utf-8-sig") as handle:
        records = list(csv.reader(handle))
    if not records:
        raise LabelError(f"{path}: empty file; expected a header row")
    header = [name.strip() for name in records[0]]
    rows: list[tuple[int, Row]] = []
    problems: list[Problem] = []
    for number, record in enumerate(records[1:], start=2):
        if not any(cell.strip() for cell in record):
            continue
        if len(record) == len(header):
            rows.append((number, dict(zip(header, record, strict=True))))
        else:
            problems.append(
                (number, f"{len(record)} values, but the header has {len(header)} columns")
            )
    return header, rows, problems


def _read_parquet(path: Path) -> tuple[list[str], list[tuple[int, Row]], list[Problem]]:
    table = pq.read_table(path)
    return table.column_names, list(enumerate(table.to_pylist(), start=1)), []


def _column_problems(path: Path, columns: Sequence[str], taxonomy: Taxonomy) -> list[str]:
    accepted = {*IMPORT_COLUMNS, *taxonomy.attributes}
    problems = [
        f"{path.name}: missing column {name!r}; the file has: {', '.join(columns) or 'none'}"
        for name in REQUIRED_COLUMNS
        if name not in columns
    ]
    problems += [
        f"{path.name}: column {name!r} appears more than once"
        for name in sorted({c for c in columns if list(columns).count(c) > 1})
    ]
    problems += [
        f"{path.name}: unknown column {name!r}; expected {', '.join(IMPORT_COLUMNS)}, an "
        f"attribute ({', '.join(taxonomy.attributes) or 'none'}) or an export column"
        for name in columns
        if name not in accepted and name not in IGNORED_COLUMNS
    ]
    return problems


def _parse_rows(
    rows: list[tuple[int, Row]],
    taxonomy: Taxonomy,
    author: str,
    origin: str,
    segments: set[str],
) -> tuple[list[LabelEvent], list[Problem]]:
    events: list[LabelEvent] = []
    problems: list[Problem] = []
    for number, row in rows:
        event, found = _parse_row(row, taxonomy, author, origin)
        found += event_problems(event, taxonomy, segments)
        problems += [(number, p) for p in found]
        events.append(event)
    return events, problems


def _parse_row(
    row: Row, taxonomy: Taxonomy, author: str, origin: str
) -> tuple[LabelEvent, list[str]]:
    problems: list[str] = []
    confidence = _number(row.get("confidence"), "confidence", problems)
    attributes = _json_attributes(row.get("attributes"), problems)
    for name in taxonomy.attributes:
        value = _number(row.get(name), f"attribute {name}", problems)
        if value is not None:
            attributes[name] = value
    event = LabelEvent(
        segment_id=_text(row.get("segment_id")) or "",
        label=_text(row.get("label")),
        author=_text(row.get("author")) or author,
        origin=_text(row.get("origin")) or origin,
        confidence=confidence,
        note=_text(row.get("note")),
        attributes=attributes,
    )
    return event, problems


def _text(value: Any) -> str | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    text = str(value).strip()
    return text or None


def _number(value: Any, what: str, problems: list[str]) -> float | None:
    if isinstance(value, str):
        value = value.strip() or None
    if value is None:
        return None
    if isinstance(value, bool):
        problems.append(f"{what} {value!r} is not a number")
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        problems.append(f"{what} {value!r} is not a number")
        return None
    return None if math.isnan(number) else number


def _json_attributes(value: Any, problems: list[str]) -> dict[str, float]:
    text = _text(value)
    if text is None:
        return {}
    try:
        raw = json.loads(text)
    except json.JSONDecodeError:
        raw = None
    if not isinstance(raw, dict):
        problems.append(f"attributes {text!r} is not a JSON object of numbers")
        return {}
    numbers = {}
    for name, item in raw.items():
        number = _number(item, f"attribute {name}", problems)
        if number is not None:
            numbers[str(name)] = number
    return numbers


def export_labels(
    store: Store,
    path: str | Path,
    *,
    fmt: str | None = None,
    rule: str = "latest",
    all_events: bool = False,
) -> int:
    """Write the current labels under `rule` (or, with `all_events`, every event) with their
    segments' log, kind, member and bounds; returns the number of rows."""
    fmt = file_format(path, fmt)
    taxonomy = store_taxonomy(store)
    events = read_events(store)
    chosen = events if all_events else resolve(events, rule)
    table = _export_table(store, with_segments(store, chosen, taxonomy), taxonomy)
    _write_atomically(Path(path), table, fmt)
    return int(table.num_rows)


def _export_table(store: Store, joined: pa.Table, taxonomy: Taxonomy) -> pa.Table:
    logs = store.logs_table().select(["log_id", "name"]).rename_columns(["log_id", "log_name"])
    joined = joined.join(logs, "log_id", join_type="left outer")
    attributes = _attribute_columns(joined.column("attributes").to_pylist(), taxonomy)
    columns: dict[str, pa.Array | pa.ChunkedArray] = {
        name: joined.column(name) for name in EVENT_COLUMNS
    }
    columns |= {name: pa.array(values, pa.float64()) for name, values in attributes.items()}
    columns |= {name: joined.column(name) for name in SEGMENT_COLUMNS}
    table = pa.table(columns)
    keys = ("log_name", "kind", "member", "start_ns", "time", "event_id")
    order = [(c, "ascending") for c in keys]
    return table.sort_by(order)


def _attribute_columns(texts: list[str | None], taxonomy: Taxonomy) -> dict[str, list[Any]]:
    values: list[dict[str, Any]] = [json.loads(t) if t else {} for t in texts]
    names = list(taxonomy.attributes)
    names += sorted({k for v in values for k in v} - set(names))
    return {name: [v.get(name) for v in values] for name in names}


def _write_atomically(path: Path, table: pa.Table, fmt: str) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        if fmt == "parquet":
            pq.write_table(table, tmp)
        else:
            _write_csv(tmp, table)
        tmp.replace(path)
    except OSError as exc:
        raise LabelError(f"{path}: cannot write it: {exc}") from exc
    finally:
        tmp.unlink(missing_ok=True)


def _write_csv(path: Path, table: pa.Table) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(table.column_names)
        for row in table.to_pylist():
            writer.writerow([_cell(v) for v in row.values()])
        handle.flush()
        os.fsync(handle.fileno())


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if hasattr(value, "isoformat"):
        return value.isoformat()
    return value
