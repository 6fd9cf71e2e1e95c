"""The commands docker/compose.yaml's label and retrain services run, started outside a
container exactly as compose would start them (the image's entrypoint, the service's command
and environment, its volumes mapped to temporary folders, only the UI's port changed to a
free one), with their healthchecks run against them: healthy while they serve, unhealthy
after a SIGTERM stopped them (within the service's stop_grace_period) and when what they
need is wrong. With docker/compose.s3.yaml (and the proxy's override) both run on a bucket of
moto's S3 server, the same one."""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import pytest
from docker_helpers import (
    DOCKER,
    HEALTHCHECK_SCRIPT,
    PROXY_FILE,
    REPO,
    S3_FILE,
    TERRAINLOG,
    compose_document,
    stages,
)

TOKEN = "compose-test-token-0123456789"
PUBLIC = "labels.example.org"
ENV = {
    "TERRAINLOG_LABEL_TOKEN": TOKEN,
    "TERRAINLOG_LABEL_HOST": PUBLIC,
    "LABEL_PROXY_USER": "ana",
    "LABEL_PROXY_HASH": "$2a$14$hash",
}
SAMPLE_LOGS = REPO / "data" / "sample" / "borealtc" / "ICE"


@dataclass
class Service:
    """A compose service as a host command line."""

    argv: list[str]
    env: dict[str, str]
    healthcheck: list[str]
    grace_s: float


def _seconds(text: str) -> float:
    units = {"s": 1, "m": 60, "h": 3600}
    return sum(float(n) * units[u] for n, u in re.findall(r"(\d+(?:\.\d+)?)([smh])", text))


def _entrypoint() -> list[str]:
    [entry] = [rest for word, rest in stages()["runtime"] if word == "ENTRYPOINT"]
    assert entry == '["terrainlog"]'
    return [str(TERRAINLOG)]


def _installed_healthcheck() -> str:
    copies = [rest.split() for word, rest in stages()["base"] if word == "COPY"]
    [copy] = [c for c in copies if c[-2] == "docker/healthcheck.py"]
    return copy[-1]


def _mounts(service: dict[str, Any], volumes_root: Path) -> dict[str, Path]:
    """Container path -> host folder: named volumes under `volumes_root`, binds as compose
    resolves them (relative to the compose file's folder)."""
    out = {}
    for volume in service["volumes"]:
        source, target = volume.split(":")[:2]
        if source.startswith((".", "/")):
            out[target] = (DOCKER / source).resolve()
        else:
            out[target] = volumes_root / source
            out[target].mkdir(parents=True, exist_ok=True)
    return out


def _mapped(word: str, mounts: dict[str, Path], port: int) -> str:
    if word == "8080":
        return str(port)
    for target, host in mounts.items():
        if word == target or word.startswith(target + "/"):
            return str(host) + word[len(target) :]
    return word


def _service(
    name: str, volumes_root: Path, port: int = 0, *overrides: Path, env: dict[str, str] = ENV
) -> Service:
    spec = compose_document(env, *overrides)["services"][name]
    mounts = _mounts(spec, volumes_root)
    env = {k: v for k, v in os.environ.items() if not k.startswith("TERRAINLOG_")}
    env |= {k: str(v) for k, v in (spec.get("environment") or {}).items()}
    test = spec["healthcheck"]["test"]
    assert test[0] == "CMD" and test[1] == Path(_installed_healthcheck()).name
    return Service(
        argv=_entrypoint() + [_mapped(w, mounts, port) for w in spec["command"]],
        env=env,
        healthcheck=[sys.executable, str(HEALTHCHECK_SCRIPT)]
        + [_mapped(w, mounts, port) for w in test[2:]],
        grace_s=_seconds(spec["stop_grace_period"]),
    )


class Running:
    """A started service: its output lines as they come."""

    def __init__(self, service: Service) -> None:
        self.service = service
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.process = subprocess.Popen(
            service.argv,
            env=service.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for stream in (self.process.stdout, self.process.stderr):
            threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream: IO[str] | None) -> None:
        assert stream is not None
        for line in stream:
            self.lines.put(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float = 120.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.5)
            except queue.Empty:
                assert self.process.poll() is None, f"exited {self.process.returncode}: {self.seen}"
                continue
            self.seen.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"no line matching {pattern!r} in {timeout} s: {self.seen}")

    def stop(self) -> int:
        """SIGTERM, as `docker stop` sends; the exit status within the grace period."""
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout=self.service.grace_s)

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


def _healthcheck(argv: list[str], env: dict[str, str]) -> tuple[int, str]:
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60, check=False)
    return done.returncode, done.stdout + done.stderr


@pytest.fixture(scope="module")
def volumes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The compose project's named volumes, the store holding the sample's ICE log."""
    root = tmp_path_factory.mktemp("volumes")
    store = root / "store"
    subprocess.run(
        [TERRAINLOG, "ingest", str(SAMPLE_LOGS), "--profile", "husky-borealtc", "--store", store],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return root


@pytest.fixture
def started() -> Iterator[list[Running]]:
    running: list[Running] = []
    yield running
    for service in running:
        service.kill()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_the_label_service_serves_and_its_healthcheck_tells(
    volumes: Path, started: list[Running]
) -> None:
    port = _free_port()
    service = _service("label", volumes, port)
    assert service.argv[1:] == [
        *("label", "--store", str(volumes / "store"), "--segments", "window"),
        *("--host", "0.0.0.0", "--port", str(port), "--allow-host", "label"),
        *("--allow-host", PUBLIC),
    ]
    label = Running(service)
    started.append(label)
    url = label.wait_for(r"^terrainlog label: \d+ segments")
    assert f":{port}/?token={TOKEN}" in url

    status, said = _healthcheck(service.healthcheck, service.env)
    assert status == 0 and said.startswith("healthy: the labelling UI on port"), said

    wrong = service.env | {"TERRAINLOG_LABEL_TOKEN": "not-the-servers-token-000"}
    status, said = _healthcheck(service.healthcheck, wrong)
    assert status == 1 and "answered 403" in said and "wrong token" in said, said
    assert "not-the-servers-token" not in said  # the probe never prints a token

    assert label.stop() == 0
    status, said = _healthcheck(service.healthcheck, service.env)
    assert status == 1 and said.startswith("unhealthy:") and "refused" in said, said


def test_the_retrain_service_loops_and_its_healthcheck_tells(
    volumes: Path, started: list[Running], tmp_path: Path
) -> None:
    service = _service("retrain", volumes)
    config = DOCKER / "config" / "retrain.yaml"
    assert service.argv[1:] == [
        *("retrain", "--store", str(volumes / "store"), "--config", str(config)),
        *("--every", "1h", "--wait", "600"),
    ]
    retrain = Running(service)
    started.append(retrain)
    retrain.wait_for(r"cycle 1")

    status, said = _healthcheck(service.healthcheck, service.env)
    assert status == 0 and f"with {config}; the config loads" in said, said

    elsewhere = [*service.healthcheck[:-1], str(tmp_path)]  # --store: a folder with no store
    status, said = _healthcheck(elsewhere, service.env)
    assert status == 1 and "not a terrainlog store" in said, said

    assert retrain.stop() == 0
    status, said = _healthcheck(service.healthcheck, service.env)
    assert status == 1 and "no `terrainlog retrain --every` process" in said, said


def _get(port: int, host: str, origin: str | None = None) -> int:
    headers = {"Host": host} | ({"Origin": origin} if origin else {})
    request = urllib.request.Request(f"http://127.0.0.1:{port}/", headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            status: int = response.status
            return status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_behind_the_proxy_the_ui_takes_no_token_and_only_the_proxys_name(
    volumes: Path, started: list[Running]
) -> None:
    port = _free_port()
    service = _service("label", volumes, port, PROXY_FILE)
    assert "--no-token" in service.argv and service.env["TERRAINLOG_LABEL_TOKEN"] == ""
    label = Running(service)
    started.append(label)
    label.wait_for(r"^terrainlog label: \d+ segments")

    status, said = _healthcheck(service.healthcheck, service.env)
    assert status == 0 and said.startswith("healthy:"), said
    # What the proxy forwards: the browsers' Host and Origin, unchanged.
    assert _get(port, PUBLIC, f"https://{PUBLIC}") == 200
    assert _get(port, "evil.example.com") == 403
    assert _get(port, PUBLIC, "https://evil.example.com") == 403
    assert label.stop() == 0


@pytest.fixture(scope="module")
def bucket_env(moto_endpoint: str) -> dict[str, str]:
    """docker/.env for compose.s3.yaml, on a bucket of moto's server holding the sample's ICE
    log (the endpoint and key the containers would be given)."""
    from conftest import S3_ENV, new_bucket

    uri = f"s3://{new_bucket(moto_endpoint)}/store"
    ingest = [TERRAINLOG, "ingest", SAMPLE_LOGS, "--profile", "husky-borealtc", "--store", uri]
    subprocess.run(ingest, check=True, capture_output=True, timeout=300)
    return ENV | {
        "TERRAINLOG_STORE_URI": uri,
        "AWS_ENDPOINT_URL": moto_endpoint,
        "AWS_ACCESS_KEY_ID": S3_ENV["AWS_ACCESS_KEY_ID"],
        "AWS_SECRET_ACCESS_KEY": S3_ENV["AWS_SECRET_ACCESS_KEY"],
    }


def test_on_a_bucket_retrain_and_the_proxied_ui_share_it_and_both_are_healthy(
    volumes: Path, started: list[Running], bucket_env: dict[str, str], tmp_path: Path
) -> None:
    uri = bucket_env["TERRAINLOG_STORE_URI"]
    cache = {"XDG_CACHE_HOME": str(tmp_path / "cache")}  # the image's ENV sets one
    retrain = _service("retrain", volumes, 0, S3_FILE, PROXY_FILE, env=bucket_env)
    port = _free_port()
    label = _service("label", volumes, port, S3_FILE, PROXY_FILE, env=bucket_env)
    for service in (retrain, label):
        service.env |= cache
        assert service.argv[service.argv.index("--store") + 1] == uri, service.argv
    assert retrain.healthcheck[-2:] == ["--store", uri]
    looping, serving = Running(retrain), Running(label)
    started.extend([looping, serving])
    looping.wait_for(r"cycle 1")
    serving.wait_for(r"^terrainlog label: \d+ segments")

    status, said = _healthcheck(retrain.healthcheck, retrain.env)
    assert status == 0 and said.rstrip().endswith(f"; {uri} is a store"), said
    status, said = _healthcheck(label.healthcheck, label.env)
    assert status == 0 and said.startswith("healthy: the labelling UI on port"), said

    empty = uri.rsplit("/", 1)[0] + "/no-store-here"
    status, said = _healthcheck([*retrain.healthcheck[:-1], empty], retrain.env)
    assert status == 1 and f"{empty}: not a terrainlog store" in said, said
    unreachable = retrain.env | {"AWS_ENDPOINT_URL": "http://127.0.0.1:9"}
    status, said = _healthcheck(retrain.healthcheck, unreachable)
    assert status == 1 and said.startswith("unhealthy:") and len(said.splitlines()) == 1, said
    assert "http://127.0.0.1:9" in said  # the endpoint it could not reach

    assert looping.stop() == 0 and serving.stop() == 0
