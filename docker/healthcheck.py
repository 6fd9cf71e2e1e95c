#!/usr/bin/env python3
"""The healthchecks of docker/compose.yaml, installed in the image as `terrainlog-healthcheck`.

    terrainlog-healthcheck label [--port 8080]
    terrainlog-healthcheck retrain --config /config/retrain.yaml [--store /store]
    terrainlog-healthcheck url URL [--expect TEXT]

Each exits 0 when the service is healthy and 1 when it is not, and prints one line saying
why (docker keeps it: `docker inspect --format '{{json .State.Health}}' CONTAINER`).

- `label`: the labelling UI answers `GET /` on loopback with its page. The UI refuses any
  request without its token (403), so the probe sends the token the server was started with
  ($TERRAINLOG_LABEL_TOKEN, which `terrainlog label` reads too); a 403 is unhealthy, and the
  probe prints the server's reason (a token that is not the server's, a Host it refuses).
- `retrain`: a `terrainlog retrain --every` loop with this config is running, the config
  loads (a broken one fails every cycle) and the store's marker reads. `--store` is what
  the loop was given: a folder or an `s3://bucket/prefix` (read with the container's AWS_*
  environment, as the loop reads it). It does not run
  `store verify`: that takes the store's writer lock to recover dead writers, reports a live
  writer's staging folder as a leftover, and grows with the tables' history.
- `url`: `GET URL` answers 200 (and its body holds TEXT): for the Ray placeholders.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import urllib.error
import urllib.request
from pathlib import Path

__all__ = ["check_label", "check_retrain", "check_url", "main"]

TIMEOUT_S = 10.0


class UnhealthyError(Exception):
    """What is wrong, in one line."""


def check_url(url: str, expect: str = "") -> str:
    """GET `url`: healthy when it answers 200 with `expect` in its body."""
    try:
        with urllib.request.urlopen(url, timeout=TIMEOUT_S) as response:
            body = response.read(1 << 20).decode("utf-8", "replace")
    except urllib.error.HTTPError as exc:
        reason = exc.read(500).decode("utf-8", "replace").strip()
        raise UnhealthyError(f"{url} answered {exc.code}: {reason or exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        raise UnhealthyError(f"{url}: {getattr(exc, 'reason', exc)}") from None
    if expect not in body:
        raise UnhealthyError(f"{url} answered 200 without {expect!r}")
    return f"{url} answered 200"


def check_label(port: int) -> str:
    """The labelling UI on 127.0.0.1:`port` serves its page to a request with its token."""
    token = os.environ.get("TERRAINLOG_LABEL_TOKEN", "")
    url = f"http://127.0.0.1:{port}/" + (f"?token={token}" if token else "")
    try:
        check_url(url, expect="<html")
    except UnhealthyError as exc:
        raise UnhealthyError(str(exc).replace(token, "…") if token else str(exc)) from None
    return f"the labelling UI on port {port} serves its page"


def check_retrain(config: Path, store: str) -> str:
    """A retrain loop on `config` runs, the config loads and the store's marker reads
    (`store` a folder or an s3:// URI, kept a string: a Path would fold `s3://` to `s3:/`)."""
    pid = _retrain_loop_pid(config)
    if pid is None:
        raise UnhealthyError(f"no `terrainlog retrain --every` process runs with --config {config}")
    from terrainlog.errors import TerrainlogError
    from terrainlog.retrain import load_config
    from terrainlog.store.store import read_marker

    try:
        load_config(config)
        read_marker(store)
    except TerrainlogError as exc:
        raise UnhealthyError(str(exc)) from None
    return f"retrain loop pid {pid} with {config}; the config loads; {store} is a store"


def _retrain_loop_pid(config: Path) -> int | None:
    """The pid of a running `terrainlog retrain ... --every ... --config CONFIG`, if any."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().decode("utf-8", "replace").split("\0")
        except OSError:
            continue  # it ended while we looked, or it is not ours to read
        if _is_retrain_loop(argv, config):
            return int(entry.name)
    return None


def _is_retrain_loop(argv: list[str], config: Path) -> bool:
    if "retrain" not in argv or not any(a == "--every" or a.startswith("--every=") for a in argv):
        return False
    if not _is_terrainlog(argv):
        return False
    given = [b for a, b in itertools.pairwise(argv) if a == "--config"]
    given += [a.removeprefix("--config=") for a in argv if a.startswith("--config=")]
    return any(Path(g) == config for g in given)


def _is_terrainlog(argv: list[str]) -> bool:
    """A Python process running the `terrainlog` script or `python -m terrainlog` (not a
    shell or an init that merely names it)."""
    if len(argv) < 3 or not Path(argv[0]).name.startswith("python"):
        return False
    return Path(argv[1]).name == "terrainlog" or argv[1:3] == ["-m", "terrainlog"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="terrainlog-healthcheck", description=__doc__)
    checks = parser.add_subparsers(dest="check", required=True)
    label = checks.add_parser("label", help="the labelling UI serves its page")
    label.add_argument("--port", type=int, default=8080)
    retrain = checks.add_parser("retrain", help="the retrain loop runs on a store")
    retrain.add_argument("--config", type=Path, required=True)
    retrain.add_argument("--store", default=os.environ.get("TERRAINLOG_STORE", "/store"))
    url = checks.add_parser("url", help="an HTTP endpoint answers 200")
    url.add_argument("url")
    url.add_argument("--expect", default="", help="text the body must hold")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.check == "label":
            said = check_label(args.port)
        elif args.check == "retrain":
            said = check_retrain(args.config, args.store)
        else:
            said = check_url(args.url, args.expect)
    except UnhealthyError as exc:
        print(f"unhealthy: {exc}", flush=True)
        return 1
    print(f"healthy: {said}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
