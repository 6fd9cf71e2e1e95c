"""Fixtures shared by the whole suite."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from terrainlog.normalized import NormalizedLog
from terrainlog.store import Store

# The property tests draw the same examples on every run and machine (derandomize: no
# example found only in CI), and a loaded machine's slow generation is not a failure.
settings.register_profile(
    "terrainlog", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "terrainlog"))

# tests/models' session fixtures and the session's Ray instance (one conftest per suite)
pytest_plugins = ["model_fixtures", "ray_fixtures"]

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample" / "borealtc"
SHARED_BOREALTC = REPO.parent / "shared" / "data" / "borealtc"


S3_ENV = {
    "AWS_ACCESS_KEY_ID": "testing",
    "AWS_SECRET_ACCESS_KEY": "testing",
    "AWS_REGION": "us-east-1",
    "TERRAINLOG_S3_LEASE_S": "5",  # a killed writer's lease lapses in seconds, not 30
}


@pytest.fixture(scope="session")
def moto_endpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real S3 API on loopback: moto's standalone server on a free port, the environment
    pointed at it (endpoint, region, credentials, a local cache of its own); stopped at the
    end of the session and the environment restored."""
    pytest.importorskip("boto3")
    pytest.importorskip("moto.server")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    endpoint = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if server.poll() is not None or time.monotonic() > deadline:
                server.kill()
                pytest.fail(f"moto's server did not start on {endpoint}")
            time.sleep(0.1)
    env = {
        **S3_ENV,
        "AWS_ENDPOINT_URL": endpoint,
        "TERRAINLOG_S3_CACHE": str(tmp_path_factory.mktemp("s3-cache")),
    }
    saved = {k: os.environ.get(k) for k in [*env, "AWS_PROFILE", "AWS_DEFAULT_REGION"]}
    os.environ.pop("AWS_PROFILE", None)
    os.environ.update(env)
    try:
        yield endpoint
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        server.terminate()
        server.wait(timeout=10)


def new_bucket(endpoint: str) -> str:
    """A fresh, empty bucket on the S3 server at `endpoint`; its name."""
    import boto3

    name = f"t-{uuid.uuid4().hex[:16]}"
    boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1").create_bucket(Bucket=name)
    return name


@pytest.fixture
def s3_bucket(moto_endpoint: str) -> str:
    """A fresh bucket on the loopback S3 server."""
    return new_bucket(moto_endpoint)


@pytest.fixture(params=["folder", "s3"])
def store_uri(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """Where a new store goes, once for each kind: a folder, and a prefix of a fresh bucket
    on the loopback S3 server."""
    if request.param == "folder":
        return str(tmp_path / "store")
    endpoint = request.getfixturevalue("moto_endpoint")
    return f"s3://{new_bucket(endpoint)}/stores/one"


@pytest.fixture
def sample_dir() -> Path:
    """The small BorealTC sample bundled with the repository."""
    return SAMPLE


@pytest.fixture
def shared_borealtc() -> Path:
    """The whole BorealTC set from ../shared, when this checkout has it."""
    if not SHARED_BOREALTC.is_dir():
        pytest.skip("../shared/data/borealtc is not present")
    return SHARED_BOREALTC


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under `root` with its size and mtime: equal snapshots mean nothing changed."""
    if not root.exists():
        return {}
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def store_snapshot():  # type: ignore[no-untyped-def]
    return snapshot


def ingest_cli(*args: str) -> int:
    """Run `terrainlog ingest` in-process, without a progress bar; returns the exit code."""
    from terrainlog.cli import main

    return main(["ingest", *args, "--no-progress", "--jobs", "1"])


def simulated_store(out: Path, seed: int = 3) -> Path:
    """`out/store`, holding one 20 s SYNTHETIC hexapod log (patches, windows and contacts)
    ingested through the CLI."""
    from terrainlog.simulate import simulate

    log = simulate(out, robot="hexapod", duration_s=20.0, seed=seed, source_labels=False)
    root = out / "store"
    assert ingest_cli(str(log.bag), "--profile", log.profile, "--store", str(root)) == 0
    return root


def read_store_logs(store: Path) -> list[dict]:  # type: ignore[type-arg]
    return sorted(Store.open(store).logs_table().to_pylist(), key=lambda r: r["name"])


def write_profile(tmp: Path, base: str, edit) -> Path:  # type: ignore[no-untyped-def]
    """A copy of builtin profile `base` changed by `edit(raw_dict)`, written under `tmp`."""
    import yaml

    from terrainlog.profiles import builtin_profiles

    raw = yaml.safe_load(builtin_profiles()[base].read_text())
    edit(raw)
    path = tmp / f"{raw['name']}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


PATCH_M = 0.3


def check_patches(root: Path) -> int:
    """Every patch of every log spans 0.3 m to within one sample's travel; returns #logs."""
    s = Store.open(root)
    segments = s.segments_table().to_pandas()
    patches = segments[segments.kind == "patch"]
    for row in read_store_logs(root):
        with NormalizedLog(s.objects.path_of(row["object_sha256"])) as log:
            distance = log.read("travel", ["distance"]).values[0]
        mine = patches[patches.log_id == row["log_id"]].sort_values("start_index")
        step = np.diff(distance).max()
        starts = mine.start_index.to_numpy()
        ends = mine.end_index.to_numpy()
        assert starts[0] == 0 and ends[-1] == len(distance)
        assert (starts[1:] == ends[:-1]).all()
        travelled = distance[ends[:-1]] - distance[starts[:-1]]  # all but the last patch
        assert np.all(np.abs(travelled - PATCH_M) <= step + 1e-9), row["name"]
        assert distance[-1] - distance[starts[-1]] < PATCH_M + step
        assert len(mine) == int(np.floor(distance[-1] / PATCH_M + 1e-12)) + 1
    return len(read_store_logs(root))
