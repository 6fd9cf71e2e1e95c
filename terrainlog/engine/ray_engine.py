"""The Ray engine: tasks on a Ray cluster, or on a Ray instance this process starts.

Every task runs with `max_retries`: a worker process that dies (killed, out of memory, its
machine gone) has its task run again elsewhere, so a task must leave nothing behind that a
second run could trip on; terrainlog's tasks write only into their own temporary folders and
return what they made to the driver, which alone writes to the store. Arguments shared by
every task of a map (the function too, where it carries data) go into Ray's object store
once. A search's independent candidates run as Ray Tune trials when the search runs on the
driver and the engine is made with `search="tune"`; as plain tasks otherwise (inside a task,
Tune would want a driver of its own).
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import socket
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from terrainlog.engine.base import Engine, EngineError, using

__all__ = ["INSTALL_HINT", "START_WAIT_ENV", "RayEngine", "import_ray", "start_wait_s"]

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = "pip install 'terrainlog[ray]'"
MAX_RETRIES = 3
# How long a local instance may take to start (docs/scaling.md): Ray's own waits (30 s for
# the raylet to register, about 15 s for its agents) are too short for a loaded machine.
START_WAIT_ENV = "TERRAINLOG_RAY_START_WAIT_S"
START_WAIT_S = 300.0
LAST_TRY_S = 30.0  # no new start with less than this left of the wait


def import_ray() -> Any:
    """The `ray` module, or an EngineError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        message = f"--engine ray needs Ray, which is not installed: {INSTALL_HINT}"
        raise EngineError(message) from exc
    return ray


class RayEngine(Engine):
    """Tasks on Ray. `address` None starts a local instance (no dashboard; `num_cpus`, default
    every core) unless this process is already connected; "auto" or "HOST:PORT" joins a
    running cluster (`ray start --head`). Only what this engine started is shut down.

    `search` says how `trials` runs a search's candidates: "tasks" (the default: milliseconds
    of overhead each) or "tune", one Ray Tune trial each (Tune's trial bookkeeping, retries
    and results folder, for seconds per trial: worth it for long trials only)."""

    name = "ray"
    shares_files = False  # a worker may be on another machine

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
        search: str = "tasks",
        _in_task: bool = False,
    ) -> None:
        if search not in ("tasks", "tune"):
            raise EngineError(f"search {search!r}: expected tasks or tune")
        self.ray = import_ray()
        self.address = address
        self.max_retries = max_retries
        self.search = search
        self.in_task = _in_task
        self.started = False
        if not self.ray.is_initialized():
            self._connect(address, num_cpus)
        self._task = self.ray.remote(max_retries=max_retries)(_call)

    def _connect(self, address: str | None, num_cpus: int | None) -> None:
        if address is not None:
            _check_reachable(address)
        options: dict[str, Any] = {"address": address, "log_to_driver": False}
        if address is None:
            options |= {"num_cpus": num_cpus, "include_dashboard": False}
        wait_s = start_wait_s()
        try:
            if address is None:
                _start_local(self.ray, options, wait_s)
            else:
                self.ray.init(**options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"at {address}" if address else "on this machine"
            raise EngineError(f"cannot start or reach a Ray cluster {where}: {exc}") from exc
        self.started = True

    def describe(self) -> dict[str, Any]:
        """The cluster this engine runs on: its head's address ("local" for an instance on
        this machine that no `--address` named), its live nodes and its CPUs as workers."""
        ray = self.ray
        address = "local"
        if self.address not in (None, "local"):
            address = str(ray.get_runtime_context().gcs_address)
        nodes = sum(1 for node in ray.nodes() if node.get("Alive"))
        workers = int(ray.cluster_resources().get("CPU", 0))
        return {"name": self.name, "address": address, "workers": workers, "nodes": nodes}

    def map(
        self, fn: Callable[..., R], items: Sequence[T], shared: tuple[Any, ...] = ()
    ) -> Iterator[tuple[int, R]]:
        ray = self.ray
        fn_ref = ray.put(fn)
        shared_refs = [ray.put(value) for value in shared]
        pending = {
            self._task.remote(fn_ref, item, self.max_retries, *shared_refs): i
            for i, item in enumerate(items)
        }
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                position = pending.pop(done[0])
                yield position, self._result(done[0], position)
        finally:
            for ref in pending:  # the caller stopped early (an error): stop what is left
                ray.cancel(ref)

    def _result(self, ref: Any, position: int) -> Any:
        from ray import exceptions

        try:
            return self.ray.get(ref)
        except exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)  # the task's own exception
            raise (cause if isinstance(cause, BaseException) else exc) from None
        except exceptions.RayError as exc:  # the worker died more often than retries allow
            raise EngineError(
                f"Ray task {position} failed after {self.max_retries} retries: {exc}"
            ) from exc

    def trials(self, objective: Callable[[T], float], candidates: Sequence[T]) -> list[float]:
        if self.search == "tasks" or self.in_task or len(candidates) <= 1:
            return super().trials(objective, candidates)
        return _tune_trials(objective, candidates, self.max_retries)

    def close(self) -> None:
        if self.started and self.ray.is_initialized():
            self.ray.shutdown()
        self.started = False


def start_wait_s() -> float:
    """The seconds a local Ray instance may take to start: $TERRAINLOG_RAY_START_WAIT_S, else
    START_WAIT_S."""
    text = os.environ.get(START_WAIT_ENV, "").strip()
    if not text:
        return START_WAIT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise EngineError(f"{START_WAIT_ENV}={text!r}: expected a number of seconds above 0")
    return value


def _start_local(ray: Any, options: dict[str, Any], wait_s: float) -> None:
    """`ray.init(**options)` starting a local instance, given `wait_s` in all. Ray's waits
    that read the environment get `wait_s` (set where not set already; the processes Ray
    starts inherit them). Two do not in Ray 2.61 (the driver's 30 s for the raylet to
    register, the raylet's 15 s for its agents' ports): a start that times out on them is
    cleaned up and made again while the wait lasts."""
    whole = str(max(int(wait_s), 1))
    for key, value in {
        "RAY_raylet_start_wait_time_s": whole,
        "RAY_gcs_server_port_wait_time_s": whole,
        "RAY_agent_register_timeout_ms": str(int(wait_s * 1000)),
        "RAY_worker_register_timeout_seconds": whole,
    }.items():
        os.environ.setdefault(key, value)
    deadline = time.monotonic() + wait_s
    tries = 0
    while True:
        tries += 1
        before = _children()
        try:
            ray.init(**options)
            return
        except Exception as exc:
            if not _timed_out(exc):
                raise
            _stop_new_children(before)
            if time.monotonic() + LAST_TRY_S > deadline:
                raise RuntimeError(
                    f"{exc} ({tries} start(s) in {wait_s:g} s; a loaded machine may need "
                    f"longer: set {START_WAIT_ENV})"
                ) from exc


def _timed_out(exc: BaseException) -> bool:
    return isinstance(exc, TimeoutError) or "timed out" in str(exc).lower()


def _children() -> set[int]:
    psutil = importlib.import_module("psutil")  # Ray ships it (ray/thirdparty_files)
    return {p.pid for p in psutil.Process().children(recursive=True)}


def _stop_new_children(before: set[int]) -> None:
    """End the processes a failed start left running: this process's children (and theirs)
    that were not there before it."""
    psutil = importlib.import_module("psutil")
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in before]
    for process in left:
        with contextlib.suppress(psutil.Error):
            process.terminate()
    _, alive = psutil.wait_procs(left, timeout=10)
    for process in alive:
        with contextlib.suppress(psutil.Error):
            process.kill()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a HOST:PORT where nothing listens (Ray itself would wait minutes for it)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto", "local": Ray finds the cluster or says there is none
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise EngineError(
            f"--address {address}: no Ray cluster answers there ({exc}); start one with "
            f"`ray start --head --port {port}` or give its head's HOST:PORT"
        ) from exc


def _call(fn: Callable[..., Any], item: Any, max_retries: int, *shared: Any) -> Any:
    """What a Ray task runs: `fn(item, *shared)`, with work nested in it (a search inside a
    fit) sent to the same cluster as tasks of their own."""
    with using(RayEngine(max_retries=max_retries, _in_task=True)):
        return fn(item, *shared)


def _tune_trials(
    objective: Callable[[Any], float], candidates: Sequence[Any], max_retries: int
) -> list[float]:
    """Every candidate as one Ray Tune trial (a grid over their positions); the losses in
    the candidates' order. A trial whose worker dies is retried `max_retries` times."""
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # no experiment tables on the console
    from ray import tune

    def trial(config: dict[str, Any], objective: Any, candidates: Any) -> dict[str, float]:
        return {"loss": float(objective(candidates[config["candidate"]]))}

    trainable = tune.with_parameters(trial, objective=objective, candidates=list(candidates))
    with tempfile.TemporaryDirectory(prefix="terrainlog-tune-") as storage:
        tuner = tune.Tuner(
            trainable,
            param_space={"candidate": tune.grid_search(list(range(len(candidates))))},
            tune_config=tune.TuneConfig(metric="loss", mode="min"),
            run_config=tune.RunConfig(
                storage_path=storage,
                verbose=0,
                failure_config=tune.FailureConfig(max_failures=max_retries),
            ),
        )
        grid = tuner.fit()
        losses: dict[int, float] = {}
        for number in range(len(grid)):
            result = grid[number]
            if result.error is not None or result.config is None or result.metrics is None:
                raise EngineError(f"a Ray Tune trial failed: {result.error or 'no result'}")
            losses[int(result.config["candidate"])] = float(result.metrics["loss"])
    return [losses[i] for i in range(len(candidates))]
