"""CSV logs: one or several files per run (e.g. BorealTC's imu_NN.csv and pro_NN.csv).

The hot path (csv_blocks.py) streams each file through pyarrow's CSV reader in blocks into
the series spill, so memory stays flat in the file's length. Any file it cannot take as it is
(text in a number column, a ragged line, a missing column, a time it doubts) is read again
here with pandas, whose only job is then to name the offending line and column."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from terrainlog.channels import channel as canonical
from terrainlog.errors import SourceError
from terrainlog.ingest.readers.base import ReadResult
from terrainlog.ingest.readers.csv_blocks import FileRead, NotFast, read_blocks
from terrainlog.ingest.series import RawSeries, SeriesBuilder
from terrainlog.ingest.sources import SourceLog
from terrainlog.profiles import CsvFileSpec, Profile
from terrainlog.profiles.model import TIME_UNITS

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["read_csv_log"]


def _load(path: Path) -> pd.DataFrame:
    import pandas as pd  # the slow path only: importing it costs a CSV ingest 0.2 s

    try:
        # Numbers parse as numbers (fast); a column with text in it stays text for _numeric
        # to name the offending line.
        frame = pd.read_csv(path, keep_default_na=False, na_values=["", "nan", "NaN"])
    except pd.errors.EmptyDataError as exc:
        raise SourceError(path, "empty file: no header and no rows") from exc
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise SourceError(path, f"not a readable CSV file: {exc}") from exc
    if frame.empty:
        raise SourceError(path, "the file has a header but no rows")
    return frame


def _numeric(frame: pd.DataFrame, column: str, path: Path) -> npt.NDArray[np.float64]:
    import pandas as pd

    raw = frame[column]
    if pd.api.types.is_numeric_dtype(raw.dtype):
        return raw.to_numpy(dtype=np.float64)
    raw = raw.astype("string")
    values = pd.to_numeric(raw, errors="coerce")
    spelled_nan = raw.str.strip().str.lower().isin(["nan", "inf", "-inf", "+inf"])
    unreadable = values.isna() & raw.notna() & ~spelled_nan
    if unreadable.any():
        row = int(np.flatnonzero(unreadable.to_numpy())[0])
        raise SourceError(
            path,
            f"column {column!r} is not numeric: line {row + 2} holds {raw.iloc[row]!r}",
        )
    return values.to_numpy(dtype=np.float64)


def _time_ns(frame: pd.DataFrame, spec: CsvFileSpec, path: Path) -> npt.NDArray[np.int64]:
    import pandas as pd

    if spec.time_column not in frame.columns:
        raise SourceError(
            path,
            f"no time column {spec.time_column!r}; columns are: {', '.join(frame.columns)}",
        )
    if spec.time_unit == "iso8601":
        try:
            stamps = pd.to_datetime(frame[spec.time_column], utc=True, format="ISO8601")
        except (ValueError, TypeError) as exc:
            raise SourceError(
                path, f"time column {spec.time_column!r} is not ISO 8601: {exc}"
            ) from exc
        if stamps.isna().any():
            row = int(np.flatnonzero(stamps.isna().to_numpy())[0])
            raise SourceError(path, f"time column {spec.time_column!r}: line {row + 2} is empty")
        return np.asarray(stamps.dt.as_unit("ns").astype("int64").to_numpy(), dtype=np.int64)
    seconds = _numeric(frame, spec.time_column, path)
    missing = ~np.isfinite(seconds)
    if missing.any():
        row = int(np.flatnonzero(missing)[0])
        raise SourceError(path, f"time column {spec.time_column!r}: line {row + 2} has no time")
    ns = seconds * TIME_UNITS[spec.time_unit]
    _check_time_range(ns, seconds, spec, path)
    return np.round(ns).astype(np.int64)


INT64_NS = 2.0**63  # nanoseconds: times from 1970 to 2262


def _check_time_range(
    ns: npt.NDArray[np.float64], raw: npt.NDArray[np.float64], spec: CsvFileSpec, path: Path
) -> None:
    """Times must fit int64 nanoseconds (1970 to 2262); name the line and a unit that fits.
    Negative times are met after cleaning (normalise), so a clock jump is named as one."""
    column, where = spec.time_column, f"csv.files.{spec.role}.time.unit"
    beyond = np.flatnonzero(ns >= INT64_NS)
    if beyond.size:
        row = int(beyond[0])
        top = float(np.max(raw))
        fits = [
            u
            for u in ("ns", "us", "ms", "s")
            if u != spec.time_unit and top * TIME_UNITS[u] < INT64_NS
        ]
        hint = (
            f"; if it holds another unit, set {where} to one of: {', '.join(fits)}" if fits else ""
        )
        raise SourceError(
            path,
            f"time column {column!r}: line {row + 2} holds {raw[row]:g}, which as "
            f"{spec.time_unit} ({where}) lies past the year 2262{hint}",
        )


def read_csv_log(log: SourceLog, profile: Profile, spill_dir: Path) -> ReadResult:
    """Read every file of one CSV run into raw channel series."""
    result = ReadResult()
    files: dict[str, FileRead] = {}
    for role, spec in profile.csv_files.items():
        path = log.roles.get(role)
        if path is None:
            if spec.required:
                raise SourceError(
                    log.path,
                    f"run {log.name} has no {role} file (a name matching {spec.pattern.pattern})",
                )
            continue
        whole = _without_torn_line(path, spill_dir / f"whole-{role}", result.warnings)
        try:
            files[role] = _read_file(whole, spec, profile, spill_dir)
        except SourceError as exc:  # name the source, not the copy without its torn line
            if whole == path:
                raise
            raise SourceError(path, exc.problem) from None

    for name, chan in profile.channels.items():
        assert chan.file is not None
        if chan.file not in files:
            message = f"run {log.name}: no {chan.file} file, so no {name} channel"
            if chan.required:
                raise SourceError(log.path, message)
            result.warnings.append(message + f"; ingesting {', '.join(_others(profile, name))}")
            continue
        result.series.append(files[chan.file].series[name])

    result.terrain = _terrain(log, profile, files, result)
    return result


TAIL_BYTES = 1 << 16  # how far back from the end a torn line's start is looked for


def _without_torn_line(path: Path, folder: Path, warnings: list[str]) -> Path:
    """`path`, or a copy without its last line where that line has no line end: a file cut
    short while it was written ends inside a row, and a number cut short (3.14159 as 3.1)
    still parses. The row is dropped with a warning, as a row with too few fields is."""
    with path.open("rb") as f:
        size = f.seek(0, 2)
        if size == 0:
            return path
        start = max(0, size - TAIL_BYTES)
        f.seek(start)
        tail = f.read()
    if tail.endswith(b"\n"):
        return path
    cut = tail.rfind(b"\n")
    if cut < 0 and start == 0:
        return path  # a header alone, without a line end: no row to drop
    if cut < 0:
        return path  # a last line over 64 KiB: the reader judges it
    keep = start + cut + 1
    folder.mkdir(parents=True, exist_ok=True)
    copy = folder / path.name
    lines = 0
    with path.open("rb") as src, copy.open("wb") as dst:  # a rare case: a copy, block-wise
        left = keep
        while left:
            block = src.read(min(left, 1 << 20))
            lines += block.count(b"\n")
            dst.write(block)
            left -= len(block)
    if lines < 2:  # only the header before it: the row is all there is, keep it for the reader
        copy.unlink()
        return path
    line = tail[cut + 1 :].decode("utf-8", "replace")
    shown = line if len(line) <= 40 else line[:37] + "..."
    warnings.append(
        f"{path.name}: its last line (line {lines + 1}, {shown!r}) has no line end, as in a "
        "file cut short while it was written; dropped"
    )
    return copy


def _read_file(path: Path, spec: CsvFileSpec, profile: Profile, spill_dir: Path) -> FileRead:
    """The channels of one file: block-wise with pyarrow, or with pandas where it balks."""
    try:
        return read_blocks(path, spec, profile, spill_dir)
    except NotFast:
        return _read_frame(path, spec, profile, spill_dir)


def _read_frame(path: Path, spec: CsvFileSpec, profile: Profile, spill_dir: Path) -> FileRead:
    """The slow path: the whole file in pandas, whose errors name the line and column."""
    frame = _load(path)
    t_ns = _time_ns(frame, spec, path)
    out = FileRead(columns=list(frame.columns))
    for name, chan in profile.channels.items():
        if chan.file != spec.role:
            continue
        missing = [f.source for f in chan.fields if f.source not in frame.columns]
        if missing:
            raise SourceError(
                path,
                f"channel {name} needs column {missing[0]!r}, which is missing; "
                f"columns are: {', '.join(frame.columns)}",
            )
        values = np.column_stack(
            [_numeric(frame, f.source, path) * f.factor + f.offset for f in chan.fields]
        )
        units = [canonical(name).unit_of(f.name) or "" for f in chan.fields]
        builder = SeriesBuilder(
            name, [f.name for f in chan.fields], units, path.name, spill_dir / f"{name}.f64"
        )
        builder.extend(t_ns, values)
        out.series[name] = builder.finish()
    terrain = profile.terrain
    if terrain.column_file == spec.role and terrain.column in frame.columns:
        raw = frame[terrain.column].astype("string")
        names = sorted({terrain.normalise(v) for v in raw.dropna() if terrain.normalise(v)})
        codes = np.full(len(raw), -1.0)
        for code, label in enumerate(names):
            codes[(raw.fillna("").map(terrain.normalise) == label).to_numpy()] = code
        out.labels = (t_ns, codes, names)
    return out


def _others(profile: Profile, name: str) -> list[str]:
    return [c for c in profile.channels if c != name]


def _terrain(
    log: SourceLog,
    profile: Profile,
    files: dict[str, FileRead],
    result: ReadResult,
) -> str | None:
    spec = profile.terrain
    read = files.get(spec.column_file or "")
    if read is not None and read.labels is not None:
        t_ns, codes, names = read.labels
        result.series.append(
            RawSeries(
                channel="source_label",
                fields=["terrain"],
                units=["code"],
                t_ns=t_ns,
                values=codes.reshape(-1, 1),
                origin=log.roles[spec.column_file or ""].name,
                categorical=True,
                labels=names,
            )
        )
        return names[0] if len(names) == 1 and (codes >= 0).all() else None
    if spec.group is not None and log.groups.get(spec.group):
        return spec.normalise(log.groups[spec.group])
    if spec.from_folder:
        return spec.normalise(log.path.name)
    return None
