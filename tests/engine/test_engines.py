"""`--engine ray` against the local engine on the session's one local Ray instance (two CPUs,
no dashboard; `ray_engine` of tests/ray_fixtures.py): ingest of the bundled BorealTC sample
(rows, objects, hashes, segments) into a folder and into a bucket of moto's S3 server, a
train's metrics, predictions and engine record (on a folder and on the bucket), a CMA-ES
search, a worker killed mid-ingest and retried, the CLI flags, the message when Ray is
missing and the start wait.
Between engines labels and metrics are equal and confidences within CONFIDENCE_TOLERANCE: a
Ray worker's BLAS runs one thread, so its sums may round differently (1.5e-6 seen)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SAMPLE

from terrainlog.cli import main
from terrainlog.datasets import DatasetSpec, create_dataset, load_dataset
from terrainlog.engine import Engine, LocalEngine
from terrainlog.ingest import discover, ingest
from terrainlog.jobs.train import train
from terrainlog.models.persist import load_model
from terrainlog.profiles import load_profile
from terrainlog.store import Store
from terrainlog.store.verify import verify

ray = pytest.importorskip("ray")

from terrainlog.engine.ray_engine import RayEngine  # noqa: E402

ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers lack tests/

PROFILE = "husky-borealtc"
KILLED_LOG = "SNOW/00"
CONFIDENCE_TOLERANCE = 1e-5  # docs/scaling.md: labels equal, confidences within 1e-5


def _same_predictions(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    """Two predictions tables: every column equal but `confidence`, within the tolerance."""
    assert len(a) == len(b) > 0
    assert [{**r, "confidence": None} for r in a] == [{**r, "confidence": None} for r in b]
    confidences = [np.array([r["confidence"] for r in rows], dtype=float) for rows in (a, b)]
    np.testing.assert_allclose(*confidences, rtol=0, atol=CONFIDENCE_TOLERANCE)


def _ingest(root: Path, engine: Engine | None) -> Store:
    store = Store.open(root, create=True)
    profile = load_profile(PROFILE)
    outcomes = ingest(store, discover([SAMPLE], profile), profile, engine=engine)
    assert [o.status for o in outcomes] == ["ingested"] * len(outcomes), outcomes
    return store


def _contents(store: Store) -> dict[str, Any]:
    """What must be equal between engines: the rows (but ingested_at), every object by hash
    (the normalised files too: the writer stamps them with the log's own clock, so the same
    log gives the same bytes), the normalised files' contents, the segments."""
    rows = sorted(store.logs_table().to_pylist(), key=lambda r: r["log_id"])
    normalised = {r["object_sha256"] for r in rows}
    objects = {
        p.parent.name + p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in (store.root / "objects").rglob("*")
        if p.is_file()
    }
    assert all(name == sha for name, sha in objects.items())  # content addressed
    return {
        "rows": [{**r, "ingested_at": None} for r in rows],
        "sources": sorted(set(objects) - normalised),
        "objects": sorted(objects),
        "normalised": [_mcap_content(store.objects.fetch(r["object_sha256"])) for r in rows],
        "segments": sorted(store.segments_table().to_pylist(), key=lambda r: r["segment_id"]),
    }


def _mcap_content(path: Path) -> tuple[list[Any], ...]:
    """An MCAP file's messages, metadata and attachments (but their times)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        messages = [
            (c.topic, s.name, m.log_time, m.publish_time, m.data)
            for s, c, m in reader.iter_messages(log_time_order=False)
        ]
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
        attachments = [(a.name, a.media_type, a.data) for a in reader.iter_attachments()]
    return messages, metadata, attachments


@pytest.fixture(scope="module")
def local_store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return _ingest(tmp_path_factory.mktemp("local") / "store", None)


def test_ray_ingest_equals_local(ray_engine: RayEngine, local_store: Store, tmp_path: Path) -> None:
    on_ray = _ingest(tmp_path / "store", ray_engine)
    local, remote = _contents(local_store), _contents(on_ray)
    assert len(local["rows"]) == 6 and len(local["sources"]) == 11 and local["segments"]
    assert remote == local
    assert verify(on_ray) == []


def test_ray_ingest_into_a_bucket_equals_local_into_a_folder(
    ray_engine: RayEngine, local_store: Store, s3_bucket: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ray tasks never open the store: only the driver talks to S3, so the workers need no
    credentials or endpoint (this module's Ray instance may well predate the S3 server's
    environment), and the bucket gets the same objects, byte for byte, as a folder."""
    uri = f"s3://{s3_bucket}/fleet"
    args = [str(SAMPLE), "--profile", PROFILE, "--store", uri, "--no-progress", "--json"]
    assert main(["ingest", *args, "--engine", "ray"]) == 0
    assert {o["status"] for o in json.loads(capsys.readouterr().out)} == {"ingested"}
    in_bucket = Store.open(uri)
    assert _contents(in_bucket) == _contents(local_store)  # every object by its sha256 too
    assert verify(in_bucket) == []
    _check_train_on_a_bucket(in_bucket, capsys)


def _check_train_on_a_bucket(in_bucket: Store, capsys: pytest.CaptureFixture[str]) -> None:
    """Folds on Ray of a dataset read from the bucket score as the local engine's folds of
    the same version; the run, its model and predictions land in the bucket."""
    spec = DatasetSpec(kind="window", split_by="segment", folds=2, channels=("wheels",), seed=1)
    ref = create_dataset(in_bucket, "wheels-s3", spec).version.ref
    local = train(in_bucket, ref, "alof-adaboost", {"n_estimators": "5"}, seed=1)
    args = ["--store", str(in_bucket.root), "--dataset", ref, "--pipeline", "alof-adaboost"]
    args += ["--param", "n_estimators=5", "--seed", "1", "--json", "--engine", "ray"]
    capsys.readouterr()
    assert main(["train", *args]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["engine"]["name"] == "ray"
    runs = {r["run_id"]: r for r in in_bucket.runs.read().to_pylist()}
    on_ray, here = runs[summary["run_id"]], runs[local.run_id]
    assert len(local.fold_metrics) == 2
    assert json.loads(on_ray["fold_metrics"]) == json.loads(here["fold_metrics"])
    predictions = [
        pq.read_table(in_bucket.objects.fetch(r["predictions_sha256"])).to_pylist()
        for r in (on_ray, here)
    ]
    _same_predictions(*predictions)
    assert verify(in_bucket) == []  # the models and predictions objects are in the bucket


class DieOnce:
    """A task that makes its result, then kills its worker process before returning it, the
    first time it runs for log `victim` (the marker file says it already died once)."""

    def __init__(self, fn: Callable[..., Any], victim: str, marker: Path) -> None:
        self.fn, self.victim, self.marker = fn, victim, marker

    def __call__(self, log: Any, *shared: Any) -> Any:
        result = self.fn(log, *shared)
        if log.name == self.victim and not self.marker.exists():
            self.marker.write_text(str(os.getpid()))
            os._exit(1)
        return result


class KillingEngine(Engine):
    """The Ray engine with one log's task killed on its first attempt."""

    name, shares_files = "ray", False

    def __init__(self, inner: RayEngine, marker: Path) -> None:
        self.inner, self.marker = inner, marker

    def map(
        self, fn: Callable[..., Any], items: Sequence[Any], shared: tuple[Any, ...] = ()
    ) -> Iterator[tuple[int, Any]]:
        return self.inner.map(DieOnce(fn, KILLED_LOG, self.marker), items, shared)


def test_killed_worker_is_retried(
    ray_engine: RayEngine, local_store: Store, tmp_path: Path
) -> None:
    marker = tmp_path / "died"
    store = _ingest(tmp_path / "store", KillingEngine(ray_engine, marker))
    assert marker.exists(), "the victim's first attempt never ran"
    assert int(marker.read_text()) != os.getpid()  # a worker died, not this process
    assert _contents(store) == _contents(local_store)  # the same rows, no orphan object
    assert verify(store) == []


def test_train_on_ray_equals_local(
    ray_engine: RayEngine,
    local_store: Store,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    spec = DatasetSpec(
        kind="window",
        split_by="segment",
        folds=2,
        channels=("wheels",),
        filters=("label != asphalt",),
    )
    create_dataset(local_store, "wheels", spec)
    ref, pipeline = "wheels@1", "alof-adaboost"
    local = train(local_store, ref, pipeline, {"n_estimators": "5"}, seed=3)
    capsys.readouterr()
    args = ["--store", str(local_store.root), "--dataset", ref, "--pipeline", pipeline]
    args += ["--param", "n_estimators=5", "--seed", "3", "--json"]
    assert main(["train", *args, "--engine", "ray"]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["engine"]["name"] == "ray" and summary["macro_f1"] == local.metrics.macro_f1
    runs = {r["run_id"]: r for r in local_store.runs.read().to_pylist()}
    remote = runs[summary["run_id"]]
    assert len(local.fold_metrics) == 2
    remote_metrics, local_metrics = (json.loads(r["metrics"]) for r in (remote, runs[local.run_id]))
    # the record says where the folds ran: this module's local instance of two CPUs, or here
    assert remote_metrics.pop("engine") == {
        "name": "ray",
        "address": "local",
        "workers": 2,
        "nodes": 1,
    }
    assert local_metrics.pop("engine") == {"name": "local", "address": "local", "workers": 1}
    for metrics in (remote_metrics, local_metrics):  # CPU time, like wall time, differs
        assert metrics.pop("fit_cpu_seconds") >= 0
    assert remote_metrics == local_metrics
    assert json.loads(remote["fold_metrics"]) == json.loads(runs[local.run_id]["fold_metrics"])
    predictions = [
        pq.read_table(local_store.objects.fetch(r["predictions_sha256"])).to_pylist()
        for r in (runs[local.run_id], remote)
    ]
    _same_predictions(*predictions)
    # the final models (their files carry a write time) predict the same labels, and
    # confidences within the tolerance
    dataset = load_dataset(local_store, ref)
    (labels, confidence), (remote_labels, remote_confidence) = (
        load_model(local_store.objects.fetch(sha), sha).predict_confidence(dataset.X)
        for sha in (local.model_sha256, remote["model_sha256"])
    )
    assert np.array_equal(labels, remote_labels) and len(labels) == len(dataset)
    np.testing.assert_allclose(confidence, remote_confidence, rtol=0, atol=CONFIDENCE_TOLERANCE)
    _check_engines_shown(local_store, remote["run_id"], local.run_id, tmp_path, capsys)


def _check_engines_shown(
    store: Store, on_ray: str, here: str, out: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`terrainlog runs` and `terrainlog report` name each run's engine."""
    capsys.readouterr()
    assert main(["runs", "--store", str(store.root)]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert "ray (local instance), 2 workers" in lines[on_ray]
    assert "local, 1 worker" in lines[here] and "ray" not in lines[here]
    assert main(["report", on_ray, here, "--store", str(store.root), "--out", str(out)]) == 0
    markdown = (out / "report.md").read_text()
    assert f"## Run {on_ray}" in markdown
    sections = markdown.split("## Run ")[1:]
    said = {s.split(":")[0]: s.split("engine: ")[1].splitlines()[0] for s in sections}
    engines = {run: line.split(";")[0] for run, line in said.items()}  # then the fit times
    assert engines == {on_ray: "ray (local instance), 2 workers", here: "local, 1 worker"}
    assert "engine ray (local instance), 2 workers" in (out / "report.html").read_text()


def test_cma_search_equals_local(ray_engine: RayEngine) -> None:
    from puppy_search_worker import SPACE, START, Sphere

    from terrainlog.models.puppy.tuning import cma_search

    ray.cloudpickle.register_pickle_by_value(sys.modules["puppy_search_worker"])

    def search(engine: Engine) -> Any:
        return cma_search(Sphere(), SPACE, START, generations=3, seed=7, engine=engine)

    assert search(ray_engine) == search(LocalEngine(2, start_method=None))


@pytest.mark.slow
def test_cma_search_on_tune_trials_equals_local(ray_engine: RayEngine) -> None:
    from puppy_search_worker import SPACE, START, Sphere

    from terrainlog.models.puppy.tuning import cma_search

    ray.cloudpickle.register_pickle_by_value(sys.modules["puppy_search_worker"])
    tune = RayEngine(search="tune")
    found = cma_search(Sphere(), SPACE, START, generations=2, seed=7, engine=tune)
    assert found == cma_search(Sphere(), SPACE, START, generations=2, seed=7)


def test_cli_ingest_on_ray(
    ray_engine: RayEngine, local_store: Store, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "store"
    args = [str(SAMPLE / "ASPHALT"), "--profile", PROFILE, "--store", str(root), "--no-progress"]
    assert main(["ingest", *args, "--engine", "ray"]) == 0
    assert ray.is_initialized()  # the CLI joined the module's instance and left it running
    (row,) = Store.open(root).logs_table().to_pylist()
    (same,) = [r for r in local_store.logs_table().to_pylist() if r["log_id"] == row["log_id"]]
    ignore = {"ingested_at": None}  # see _contents
    assert {**row, **ignore} == {**same, **ignore}
    capsys.readouterr()
    assert main(["ingest", *args, "--address", "127.0.0.1:1"]) == 1
    assert "--address is for --engine ray" in capsys.readouterr().err


def test_missing_ray_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    root = tmp_path / "store"
    args = [str(SAMPLE / "ASPHALT"), "--profile", PROFILE, "--store", str(root), "--engine", "ray"]
    assert main(["ingest", *args]) == 1
    assert "pip install 'terrainlog[ray]'" in capsys.readouterr().err
    assert not root.exists()  # refused before the store was made


def test_local_runs_never_import_ray(tmp_path: Path) -> None:
    script = (
        "import sys; from terrainlog.cli import main; "
        f"code = main(['ingest', {str(SAMPLE / 'ASPHALT')!r}, '--profile', {PROFILE!r}, "
        f"'--store', {str(tmp_path / 'store')!r}, '--no-progress', '--json']); "
        "print(json.dumps([code, 'ray' in sys.modules]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", "import json; " + script],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert json.loads(out.splitlines()[-1]) == [0, False]


@pytest.mark.slow
def test_tuned_puppy_train_on_ray_equals_local(
    ray_engine: RayEngine, local_store: Store, tmp_path: Path
) -> None:
    """CMA-ES inside every fold task: its candidates are Ray tasks nested in the fold's."""
    from terrainlog.segment.spec import WindowSpec
    from terrainlog.segment.stored import segment_stored

    shutil.copytree(local_store.root, tmp_path / "store")
    store = Store.open(tmp_path / "store")
    segment_stored(store, WindowSpec(length_s=5.0, stride_s=5.0))
    spec = DatasetSpec(
        kind="window",
        filters=("param.length_s == 5",),
        channels=("wheels",),
        folds=2,
        targets="step",
    )
    create_dataset(store, "steps", spec)
    params = {"n_nodes": "20", "cma_generations": "1", "inner_folds": "2"}
    runs = [
        train(store, "steps@1", "puppy-rc", params, seed=3, allow_untestable=True, engine=engine)
        for engine in (None, ray_engine)
    ]
    local, remote = runs
    assert local.step_metrics is not None and remote.step_metrics is not None
    assert remote.metrics.as_json() == local.metrics.as_json()
    assert remote.step_metrics.as_json() == local.step_metrics.as_json()


def test_an_address_where_no_cluster_listens_is_named() -> None:
    import socket

    from terrainlog.engine import EngineError
    from terrainlog.engine.ray_engine import _check_reachable

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # free once closed
    with pytest.raises(EngineError, match=f"--address 127.0.0.1:{port}: no Ray cluster"):
        _check_reachable(f"127.0.0.1:{port}")


def test_the_start_wait_is_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from terrainlog.engine import EngineError
    from terrainlog.engine.ray_engine import START_WAIT_ENV, START_WAIT_S, start_wait_s

    monkeypatch.delenv(START_WAIT_ENV, raising=False)
    assert start_wait_s() == START_WAIT_S == 300
    monkeypatch.setenv(START_WAIT_ENV, " 90.5 ")
    assert start_wait_s() == 90.5
    for bad in ("soon", "0", "-5", "nan", "inf"):
        monkeypatch.setenv(START_WAIT_ENV, bad)
        with pytest.raises(EngineError, match=f"^{START_WAIT_ENV}='{bad}': expected a number"):
            start_wait_s()


def test_a_bad_start_wait_is_one_line_before_ray_starts(tmp_path: Path) -> None:
    root = tmp_path / "store"
    args = [str(SAMPLE / "ASPHALT"), "--profile", PROFILE, "--store", str(root), "--engine", "ray"]
    done = subprocess.run(
        [sys.executable, "-m", "terrainlog", "ingest", *args],
        capture_output=True,
        text=True,
        env=os.environ | {"TERRAINLOG_RAY_START_WAIT_S": "a while"},
        check=False,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        "terrainlog: error: TERRAINLOG_RAY_START_WAIT_S='a while': expected a number of "
        "seconds above 0"
    ]
    assert not root.exists()


class SlowStartingRay:
    """Stands in for `ray` where a real one cannot be made to time out at will: its first
    `init` starts a real child process (as Ray starts its raylet) and then times out with
    Ray's message; the next one succeeds."""

    def __init__(self) -> None:
        self.started: list[subprocess.Popen[bytes]] = []

    def init(self, **options: Any) -> None:
        if not self.started:
            self.started.append(
                subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
            )
            raise Exception("The current node timed out during startup. This could happen ...")


def test_a_start_that_times_out_is_cleaned_up_and_made_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from terrainlog.engine.ray_engine import _start_local

    waits = ("raylet_start_wait_time_s", "gcs_server_port_wait_time_s", "agent_register_timeout_ms")
    for name in waits:
        monkeypatch.delenv(f"RAY_{name}", raising=False)  # restored after the test
    monkeypatch.setenv("RAY_worker_register_timeout_seconds", "77")  # set by hand: kept
    slow = SlowStartingRay()
    _start_local(slow, {"num_cpus": 2}, wait_s=120)
    [left] = slow.started
    assert left.wait(timeout=15) is not None  # the failed start's process was ended
    given = {k.removeprefix("RAY_"): v for k, v in os.environ.items() if k.startswith("RAY_")}
    assert {k: given[k] for k in (*waits, "worker_register_timeout_seconds")} == {
        "raylet_start_wait_time_s": "120",
        "gcs_server_port_wait_time_s": "120",
        "agent_register_timeout_ms": "120000",
        "worker_register_timeout_seconds": "77",
    }
