"""The ingest run: many logs in parallel into the store, each one all or nothing."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import terrainlog
from terrainlog.errors import TerrainlogError
from terrainlog.ingest.normalise import normalise
from terrainlog.ingest.readers import read_log
from terrainlog.ingest.sources import SourceLog, run_key
from terrainlog.profiles import Profile
from terrainlog.store import StagedLog, Store, copy_and_hash, hash_file

__all__ = ["LogOutcome", "ingest", "log_id_of"]

COMMIT_EVERY = 32  # logs per Delta commit: a killed run keeps what it committed so far


@dataclass
class LogOutcome:
    name: str
    path: str
    status: Literal["ingested", "unchanged", "failed"]
    log_id: str | None = None
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    channels: list[str] = field(default_factory=list)
    samples: int = 0
    source_samples: int = 0
    segments: int = 0
    duration_s: float = 0.0
    seconds: float = 0.0

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def log_id_of(profile: Profile, files: list[tuple[str, str]]) -> str:
    """Same profile and same bytes give the same id, wherever the files lie."""
    text = "\n".join(["terrainlog-log-1", profile.sha256, *(f"{n}:{s}" for n, s in files)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _relative(log: SourceLog, path: Path) -> str:
    return path.name if log.kind != "rosbag2" else str(path.relative_to(log.path))


def prepare(
    log: SourceLog,
    profile: Profile,
    staging: Path,
    known: frozenset[str],
    viewer_topics: bool,
) -> tuple[LogOutcome, StagedLog | None]:
    """Worker side: hash and stage one log's sources, normalise it, build its row."""
    started = time.perf_counter()
    outcome = LogOutcome(name=log.name, path=str(log.path), status="failed")
    folder = staging / f"{run_key(log.name)}-{uuid.uuid4().hex[:8]}"  # names may repeat
    try:
        folder.mkdir(parents=True)
        files = log.files()
        hashes = [hash_file(p) for p in files]
        named = [(_relative(log, p), sha) for p, (sha, _) in zip(files, hashes, strict=True)]
        log_id = outcome.log_id = log_id_of(profile, named)
        if log_id in known:
            outcome.status = "unchanged"
            return outcome, None
        staged: list[tuple[Path, str]] = []
        for i, p in enumerate(files):
            dst = folder / f"source-{i}"
            sha, _ = copy_and_hash(p, dst)
            staged.append((dst, sha))
        read = read_log(log, profile, folder)
        out = folder / "normalised.mcap"
        source_sha = hashlib.sha256("\n".join(f"{n}:{s}" for n, s in named).encode()).hexdigest()
        result = normalise(
            read,
            profile,
            log.path,
            out,
            source_meta={
                "kind": log.kind,
                "path": str(log.path),
                "sha256": source_sha,
                "files": json.dumps([{"path": n, "sha256": s} for n, s in named]),
            },
            log_meta={"log_id": log_id, "name": log.name, "terrain": read.terrain or ""},
            viewer_topics=viewer_topics,
        )
        sha, size = hash_file(out)
        staged.append((out, sha))
        row = {
            "log_id": log_id,
            "name": log.name,
            "source_kind": log.kind,
            "source_path": str(log.path),
            "source_sha256": source_sha,
            "source_files": [
                {"path": n, "sha256": s, "bytes": b}
                for (n, s), (_, b) in zip(named, hashes, strict=True)
            ],
            "profile": profile.name,
            "profile_sha256": profile.sha256,
            "robot": profile.robot,
            "start_ns": result.clock.start_ns,
            "duration_s": result.clock.duration_s,
            "rate_hz": result.clock.rate_hz,
            "sample_count": result.clock.count,
            "channels": [c.channel for c in result.channels],
            "channel_stats": [asdict(c) for c in result.channels],
            "terrain": read.terrain,
            "object_sha256": sha,
            "object_bytes": size,
            "terrainlog_version": terrainlog.__version__,
            "ingested_at": datetime.now(UTC),
            "warnings": result.warnings,
        }
        outcome.status = "ingested"
        outcome.warnings = result.warnings
        outcome.channels = [c.channel for c in result.channels]
        outcome.samples = result.clock.count
        outcome.source_samples = sum(c.source_samples for c in result.channels)
        outcome.duration_s = result.clock.duration_s
        outcome.segments = len(result.segments)
        return outcome, StagedLog(row=row, objects=staged, segments=result.segments)
    except TerrainlogError as exc:
        outcome.error = str(exc)
        return outcome, None
    except Exception as exc:  # a reader bug must not take the other logs down
        outcome.error = f"{log.path}: unexpected {type(exc).__name__}: {exc}"
        return outcome, None
    finally:
        outcome.seconds = time.perf_counter() - started


def ingest(
    store: Store,
    logs: list[SourceLog],
    profile: Profile,
    *,
    jobs: int = 1,
    viewer_topics: bool = False,
    on_done: Callable[[LogOutcome], None] | None = None,
) -> list[LogOutcome]:
    """Ingest `logs`; failures are reported in the outcomes, good logs still land.

    With `jobs` > 1 the logs are read in worker processes started by a fork server, so a
    script calling this must guard its entry point with `if __name__ == "__main__":`.
    """
    known = frozenset(store.log_ids())
    outcomes: list[LogOutcome] = []
    pending: list[StagedLog] = []

    def flush() -> None:
        committed = set(store.commit_logs(pending, f"ingest {len(pending)} logs"))
        for staged in pending:
            if staged.row["log_id"] not in committed:  # a concurrent run committed it first
                for o in outcomes:
                    if o.log_id == staged.row["log_id"] and o.status == "ingested":
                        o.status = "unchanged"
        pending.clear()

    def collect(outcome: LogOutcome, staged: StagedLog | None) -> None:
        outcomes.append(outcome)
        if staged is not None:
            pending.append(staged)
            if len(pending) >= COMMIT_EVERY:
                flush()
        if on_done is not None:
            on_done(outcome)

    with store.staging() as staging:
        if jobs <= 1:
            for log in logs:
                collect(*prepare(log, profile, staging, known, viewer_topics))
        else:
            # Not fork: the parent holds Delta Lake's native runtime, which must not be forked.
            context = multiprocessing.get_context("forkserver")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
                futures = [
                    pool.submit(prepare, log, profile, staging, known, viewer_topics)
                    for log in logs
                ]
                for future in as_completed(futures):
                    collect(*future.result())
        if pending:
            flush()
    order = {str(log.path) + log.name: i for i, log in enumerate(logs)}
    outcomes.sort(key=lambda o: order.get(o.path + o.name, 0))
    return outcomes
