"""Reading normalised MCAP into numpy, against baselines measured in the same run.

Reads every channel of every log of a store with NormalizedLog.read. A sample is one time step
of one channel (a channel read over a log's whole clock returns sample_count time steps); its
values are time steps x fields. Baselines on the same files:

  raw bytes      f.read() of every file: what the disk and page cache allow
  JSON/sample    the same data as one JSON message per sample in an MCAP file (written first,
                 not timed), read back with the mcap reader and json.loads into numpy; this is
                 the ~67 k samples/s a naive per-sample format gives

Two diagnostic rows split the terrainlog figure: iterating the MCAP messages without decoding
them, and decoding the SampleBlock CDR directly with numpy instead of rosbags (a bound on what
the reader could reach, not something terrainlog does).

The goal is at least 5 M samples/s. The figures are printed, never asserted.

A second table reads windows of a long log, as the labelling UI's cold switch does (open the
file, read every channel over one segment and its context): a 3 h log of 10 one-field
signals at 200 Hz (21.6 M samples), made once by bench/label_ui.py's maker and kept under
bench/out/label_ui_cache/. Each window (2.56 s and 1.28 s either side) is read on a freshly
opened file by terrainlog (chunk and message indexes) and, as the baseline in the same run,
through the `mcap` reader's `iter_messages` with the same time bounds (what NormalizedLog did
before). Goal: the UI's cold switch under 200 ms, of which this read is the part that grew
with the log.

    python bench/read_normalized.py                          # store from BorealTC
    python bench/read_normalized.py --source bag --bag-gb 0.2
    python bench/read_normalized.py --store PATH             # an existing store
    python bench/read_normalized.py --long-only [--long-hours 3] [--windows 20]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    DEFAULT_BOREALTC,
    best_of,
    check_free_space,
    machine,
    print_table,
    run_ingest,
    write_json,
)

NAME = "read_normalized"


def object_paths(store_root: Path) -> list[Path]:
    from terrainlog.store import Store

    store = Store.open(store_root)
    rows = sorted(store.logs_table().to_pylist(), key=lambda r: r["name"])
    return [store.objects.path_of(r["object_sha256"]) for r in rows]


# --------------------------------------------------------------------------- readers


def read_terrainlog(paths: list[Path]) -> tuple[int, int]:
    """Every channel of every file with NormalizedLog.read_all (one pass); (steps, values)."""
    from terrainlog.normalized import NormalizedLog

    steps = values = 0
    for path in paths:
        with NormalizedLog(path) as log:
            for samples in log.read_all().values():
                steps += samples.values.shape[1]
                values += samples.values.size
    return steps, values


def read_per_channel(paths: list[Path]) -> tuple[int, int]:
    """Every channel of every file with one NormalizedLog.read call each; (steps, values)."""
    from terrainlog.normalized import NormalizedLog

    steps = values = 0
    for path in paths:
        with NormalizedLog(path) as log:
            for channel in log.channels:
                samples = log.read(channel)
                steps += samples.values.shape[1]
                values += samples.values.size
    return steps, values


def read_raw(paths: list[Path]) -> int:
    size = 0
    for path in paths:
        with path.open("rb") as f:
            size += len(f.read())
    return size


def read_mcap_only(paths: list[Path]) -> int:
    """Iterate the channels' messages (CRCs validated, log-time order, as NormalizedLog does)
    in one pass per file, without decoding them."""
    from mcap.reader import make_reader

    count = 0
    for path in paths:
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            topics = [f"/terrainlog/{name}" for name in meta["terrainlog.channels"]]
            for _s, _c, message in reader.iter_messages(topics=topics):
                count += len(message.data)
    return count


_HEAD = struct.Struct("<qdQI")  # clock_start_ns, rate_hz, first_index, sample_count


def _strings(data: bytes, pos: int) -> int:
    """Skip a CDR string[] starting at `pos` (offsets count from the CDR payload start, 4)."""
    (n,) = struct.unpack_from("<I", data, pos)
    pos += 4
    for _ in range(n):
        pos = 4 + ((pos - 4 + 3) & ~3)
        (length,) = struct.unpack_from("<I", data, pos)
        pos += 4 + length
    return pos


def decode_block(data: bytes) -> tuple[int, int, int, np.ndarray, np.ndarray]:
    """A SampleBlock from CDR (little endian) with numpy: first, count, fields, values, valid."""
    _start, _rate, first, count = _HEAD.unpack_from(data, 4)
    pos = _strings(data, 4 + 28)
    (nfields,) = struct.unpack_from("<I", data, 4 + 28)
    pos = 4 + ((pos - 4 + 3) & ~3)
    pos = _strings(data, pos)
    pos = 4 + ((pos - 4 + 3) & ~3)
    (nvalues,) = struct.unpack_from("<I", data, pos)
    pos = 4 + ((pos + 4 - 4 + 7) & ~7)
    values = np.frombuffer(data, np.float64, nvalues, pos)
    pos += 8 * nvalues
    pos = 4 + ((pos - 4 + 3) & ~3)
    (nvalid,) = struct.unpack_from("<I", data, pos)
    valid = np.frombuffer(data, np.uint8, nvalid, pos + 4)
    return first, count, nfields, values, valid


def read_direct(paths: list[Path]) -> tuple[int, int]:
    """Like read_terrainlog, but one pass per file, blocks decoded with decode_block."""
    from mcap.reader import make_reader

    steps = total = 0
    for path in paths:
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            assert summary is not None
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            n = int(meta["terrainlog.resample"]["sample_count"])
            # the channels NormalizedLog lists; the file may hold other topics (segments)
            topics = [f"/terrainlog/{name}" for name in meta["terrainlog.channels"]]
            arrays: dict[str, tuple[np.ndarray, np.ndarray]] = {}
            for _s, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                first, count, nfields, values, valid = decode_block(message.data)
                if channel.topic not in arrays:
                    arrays[channel.topic] = (np.full((nfields, n), np.nan), np.zeros(n, bool))
                out, ok = arrays[channel.topic]
                stop = min(first + count, n)
                out[:, first:stop] = values.reshape(nfields, count)[:, : stop - first]
                ok[first:stop] = valid[: stop - first]
            for out, _ok in arrays.values():
                steps += out.shape[1]
                total += out.size
    return steps, total


def rewrite(paths: list[Path], folder: Path, compression: str) -> list[Path]:
    """The same messages and metadata, in chunks compressed with `compression` (not timed)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, path in enumerate(paths):
        target = folder / f"{i}.mcap"
        with path.open("rb") as fin, target.open("wb") as fout:
            reader = make_reader(fin)
            summary = reader.get_summary()
            assert summary is not None
            writer = Writer(fout, compression=CompressionType[compression.upper()])
            writer.start(profile="ros2", library="bench rewrite")
            schemas = {
                sid: writer.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                for sid, s in summary.schemas.items()
            }
            channels = {
                cid: writer.register_channel(
                    topic=c.topic,
                    message_encoding=c.message_encoding,
                    schema_id=schemas[c.schema_id],
                    metadata=dict(c.metadata),
                )
                for cid, c in summary.channels.items()
            }
            for _s, channel, message in reader.iter_messages(log_time_order=False):
                writer.add_message(
                    channel_id=channels[channel.id],
                    log_time=message.log_time,
                    publish_time=message.publish_time,
                    data=message.data,
                )
            for meta in reader.iter_metadata():
                writer.add_metadata(name=meta.name, data=dict(meta.metadata))
            writer.finish()
        out.append(target)
    return out


# --------------------------------------------------------------------------- JSON baseline


def write_json_mcap(paths: list[Path], out: Path, limit: int) -> tuple[int, int]:
    """The first `limit` samples as one JSON message each, in time order within each log, as
    a logger would write them; (samples, values)."""
    from mcap.writer import Writer

    from terrainlog.normalized import NormalizedLog

    samples = values = 0
    with out.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="bench json baseline")
        channels: dict[str, int] = {}
        for path in paths:
            if samples >= limit:
                break
            with NormalizedLog(path) as log:
                pending: list[tuple[int, int, str]] = []  # (time, channel id, JSON)
                for channel, info in log.channels.items():
                    if channel not in channels:
                        schema = writer.register_schema(
                            name=f"sample.{channel}", encoding="jsonschema", data=b"{}"
                        )
                        channels[channel] = writer.register_channel(
                            topic=f"/json/{channel}", message_encoding="json", schema_id=schema
                        )
                    read = log.read(channel)
                    stop = min(read.values.shape[1], limit - samples)
                    times = log.times_ns(0, stop).tolist()
                    rows = read.values[:, :stop].T.tolist()
                    valid = read.valid[:stop].tolist()
                    for t, row, ok in zip(times, rows, valid, strict=True):
                        sample = {
                            "t_ns": t,
                            "valid": ok,
                            **dict(zip(info.fields, row, strict=True)),
                        }
                        pending.append((t, channels[channel], json.dumps(sample)))
                    samples += stop
                    values += stop * len(info.fields)
                pending.sort(key=lambda m: (m[0], m[1]))
                for t, cid, text in pending:
                    writer.add_message(
                        channel_id=cid, log_time=t, publish_time=t, data=text.encode()
                    )
        writer.finish()
    return samples, values


def read_json_mcap(path: Path) -> tuple[int, int]:
    """Every JSON sample back into one (fields, samples) float array per channel."""
    from mcap.reader import make_reader

    rows: dict[str, list[list[float]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        # file order: messages lie in time order within each log, and the logs of a data set
        # may overlap in time (BorealTC's all start at 0), which a log-time merge would sort
        for _s, channel, message in reader.iter_messages(log_time_order=False):
            sample = json.loads(message.data)
            del sample["t_ns"], sample["valid"]
            rows.setdefault(channel.topic, []).append(list(sample.values()))
    steps = values = 0
    for r in rows.values():
        array = np.asarray(r, dtype=np.float64).T
        steps += array.shape[1]
        values += array.size
    return steps, values


# --------------------------------------------------------------------------- main


# --------------------------------------------------------------------------- long log


def _window_mcap_reader(log: Any, channels: list[str], lo: int, hi: int) -> int:
    """The window through mcap's iter_messages (time bounds, file order), decoded with
    terrainlog's block decoder into arrays: the read path before the chunk-index reader."""
    from terrainlog.normalized.blocks import BlockDecoder

    decoder, lookback = BlockDecoder(), int(log.resample_info().get("block_samples", 0))
    out = {c: np.full((len(log.channels[c].fields), hi - lo), np.nan) for c in channels}
    topics = {f"/terrainlog/{c}": c for c in channels}
    log._open_file()
    for _s, channel, message in log._reader.iter_messages(
        topics=list(topics),
        starting_at=log._time_of(max(lo - lookback, 0)),
        ending_before=log._time_of(hi),
        log_time_order=False,
    ):
        block = decoder.decode(message.data)
        first, count = int(block.first_index), int(block.sample_count)
        a, b = max(first, lo), min(first + count, hi)
        if a < b:
            out[topics[channel.topic]][:, a - lo : b - lo] = block.values[:, a - first : b - first]
    return sum(v.shape[1] for v in out.values())


def long_window_rows(hours: float, windows: int, repeat: int) -> dict[str, Any]:
    """Cold window reads of the label UI bench's long log: terrainlog against the mcap
    reader, each window on a freshly opened file; milliseconds per window."""
    import label_ui
    from _common import OUT

    from terrainlog.store import Store

    root, made_s = label_ui.make_store(OUT / "label_ui_cache", hours)
    store = Store.open(root)
    row = store.logs_table().to_pylist()[0]
    rate = float(row["rate_hz"])
    span, context = int(2.56 * rate), int(1.28 * rate)
    times: dict[str, list[float]] = {"terrainlog": [], "mcap": []}
    with store.open_log(row) as log:
        count = log.sample_count
        channels = [c for c in log.channels if c != "source_label"]
    starts = np.linspace(context, count - span - context, windows).astype(int).tolist()
    for _round in range(repeat):
        for start in starts:
            lo, hi = start - context, start + span + context
            for name, taken in times.items():
                t0 = time.perf_counter()
                with store.open_log(row) as log:
                    if name == "terrainlog":
                        log.read_many(dict.fromkeys(channels), lo, hi)
                    else:
                        _window_mcap_reader(log, channels, lo, hi)
                taken.append(time.perf_counter() - t0)
    return {
        "hours": hours,
        "samples": count * len(channels),
        "channels": len(channels),
        "window_samples": hi - lo,
        "windows": windows,
        "rounds": repeat,
        "made_s": made_s,
        "ms": {k: sorted(1e3 * t for t in v) for k, v in times.items()},
    }


def print_long(long: dict[str, Any]) -> None:
    def p(values: list[float], q: float) -> float:
        return values[min(int(q * len(values)), len(values) - 1)]

    base = long["ms"]["mcap"]
    rows = [
        (name, p(v, 0.5), p(v, 0.95), max(v), p(base, 0.5) / p(v, 0.5))
        for name, v in (
            ("window of a long log: terrainlog (chunk + message index)", long["ms"]["terrainlog"]),
            ("baseline: the same window via mcap iter_messages", base),
        )
    ]
    print_table(
        f"window of a long log ({long['hours']:g} h, {long['channels']} channels, "
        f"{long['samples'] / 1e6:.1f} M samples): open + read {long['window_samples']} samples "
        f"of every channel, {long['windows']} windows x {long['rounds']} rounds, ms",
        ["", "median ms", "p95 ms", "max ms", "x faster than mcap"],
        rows,
    )


def build_store(args: argparse.Namespace, tmp: Path) -> tuple[Path, dict[str, Any]]:
    if args.store is not None:
        return args.store, {"store": str(args.store)}
    store = tmp / "store"
    if args.source == "borealtc":
        if not args.borealtc.is_dir():
            raise SystemExit(f"no BorealTC set at {args.borealtc} (give --borealtc or --store)")
        print(f"building a store from {args.borealtc} ...")
        r = run_ingest([args.borealtc], "husky-borealtc", store, jobs=1)
        return store, {"source": str(args.borealtc), "ingest_s": r["seconds"]}
    from _genbag import generate

    check_free_space(tmp, int(args.bag_gb * 3.5e9) + (200 << 20))
    print(f"generating a {args.bag_gb} GB bag and building a store from it ...")
    info = generate(tmp / "bag", gb=args.bag_gb)
    r = run_ingest([tmp / "bag"], "ros2-generic", store, jobs=1)
    return store, {"source": "generated bag", "bag": info.as_json(), "ingest_s": r["seconds"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--source", choices=["borealtc", "bag"], default="borealtc")
    parser.add_argument("--borealtc", type=Path, default=DEFAULT_BOREALTC, help="BorealTC folder")
    parser.add_argument("--bag-gb", type=float, default=0.2, help="--source bag: size, GB")
    parser.add_argument("--store", type=Path, help="read this existing store instead")
    parser.add_argument("--repeat", type=int, default=3, help="runs per reader; best counts")
    parser.add_argument(
        "--json-limit", type=int, default=1_000_000, help="samples in the JSON baseline"
    )
    parser.add_argument("--tmp", type=Path, default=Path(tempfile.gettempdir()), help="scratch")
    parser.add_argument("--long-hours", type=float, default=3.0, help="the long log, hours")
    parser.add_argument("--windows", type=int, default=20, help="windows of the long log")
    parser.add_argument("--skip-long", action="store_true", help="no long-log window rows")
    parser.add_argument("--long-only", action="store_true", help="only the long-log rows")
    args = parser.parse_args()

    result: dict[str, Any] = {"machine": machine(), "args": vars(args)}
    if not args.skip_long:
        result["long_log_window"] = long = long_window_rows(
            args.long_hours, args.windows, args.repeat
        )
        print_long(long)
        load = result["machine"]["load_average"][0]
        print(f"  load average (1 min): {load:.2f} at the start, {os.getloadavg()[0]:.2f} now")
        if args.long_only:
            write_json(NAME, result)
            return
    with tempfile.TemporaryDirectory(prefix="terrainlog-bench-", dir=args.tmp) as scratch:
        tmp = Path(scratch)
        store, result["store"] = build_store(args, tmp)
        paths = object_paths(store)
        file_bytes = sum(p.stat().st_size for p in paths)
        print(f"{len(paths)} normalised logs, {file_bytes / 1e6:.1f} MB")

        t_tl, (steps, values) = best_of(args.repeat, lambda: read_terrainlog(paths))
        t_each, _ = best_of(args.repeat, lambda: read_per_channel(paths))
        t_raw, _ = best_of(args.repeat, lambda: read_raw(paths))
        t_mcap, _ = best_of(args.repeat, lambda: read_mcap_only(paths))
        t_direct, (d_steps, d_values) = best_of(args.repeat, lambda: read_direct(paths))
        assert (d_steps, d_values) == (steps, values), ((d_steps, d_values), (steps, values))

        variants: dict[str, tuple[float, int]] = {}
        for compression in ("lz4", "none"):
            copies = rewrite(paths, tmp / compression, compression)
            t_variant, _ = best_of(args.repeat, lambda copies=copies: read_direct(copies))
            variants[compression] = (t_variant, sum(p.stat().st_size for p in copies))

        json_path = tmp / "samples.json.mcap"
        t0 = time.perf_counter()
        j_written, _ = write_json_mcap(paths, json_path, args.json_limit)
        json_write_s = time.perf_counter() - t0
        json_bytes = json_path.stat().st_size
        t_json, (j_steps, j_values) = best_of(
            max(1, args.repeat - 1), lambda: read_json_mcap(json_path)
        )
        assert j_steps == j_written

    rate = steps / t_tl
    json_rate = j_steps / t_json
    raw_rate = steps / t_raw  # the same files' samples, at the speed of reading their bytes
    rows = []

    def row(name: str, n_steps: int, n_values: int, seconds: float) -> None:
        r = n_steps / seconds
        rows.append((name, n_steps, r, n_values / seconds, seconds, r / json_rate, r / raw_rate))

    row("NormalizedLog.read_all (terrainlog)", steps, values, t_tl)
    row("NormalizedLog.read, per channel", steps, values, t_each)
    row("baseline: raw bytes, f.read()", steps, values, t_raw)
    row("baseline: one JSON message per sample", j_steps, j_values, t_json)
    row("  diag: mcap iter_messages, no decode", steps, values, t_mcap)
    row("  diag: direct CDR decode with numpy", steps, values, t_direct)
    for compression, (seconds, _size) in variants.items():
        row(f"  diag: direct decode, {compression} chunks", steps, values, seconds)
    print_table(
        f"read normalised MCAP, best of {args.repeat}; sample = one time step of one channel "
        "(goal >= 5 M samples/s)",
        ["", "samples", "samples/s", "values/s", "seconds", "x JSON", "of raw"],
        rows,
    )
    print(
        f"  {len(paths)} files, {file_bytes / 1e6:.1f} MB; JSON baseline: {j_steps:,} samples, "
        f"{json_bytes / 1e6:.1f} MB, written in {json_write_s:.1f} s"
    )
    for compression, (_t, size) in variants.items():
        print(f"  the files rewritten with {compression} chunks: {size / 1e6:.1f} MB")
    load = result["machine"]["load_average"][0]
    print(f"  load average (1 min): {load:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")
    result.update(
        {
            "files": len(paths),
            "file_bytes": file_bytes,
            "samples": steps,
            "values": values,
            "terrainlog": {"seconds": t_tl, "samples_per_s": rate, "values_per_s": values / t_tl},
            "raw_bytes": {
                "seconds": t_raw,
                "samples_per_s": raw_rate,
                "bytes_per_s": file_bytes / t_raw,
            },
            "json_per_sample": {
                "seconds": t_json,
                "samples": j_steps,
                "values": j_values,
                "samples_per_s": json_rate,
                "values_per_s": j_values / t_json,
                "file_bytes": json_bytes,
                "write_s": json_write_s,
            },
            "diag_mcap_only": {"seconds": t_mcap, "samples_per_s": steps / t_mcap},
            "diag_direct_decode": {"seconds": t_direct, "samples_per_s": steps / t_direct},
            "diag_direct_decode_recompressed": {
                c: {"seconds": t, "samples_per_s": steps / t, "file_bytes": size}
                for c, (t, size) in variants.items()
            },
            "ratio_to_json": rate / json_rate,
            "ratio_to_raw": rate / raw_rate,
            "goal_samples_per_s": 5e6,
        }
    )
    write_json(NAME, result)


if __name__ == "__main__":
    main()
