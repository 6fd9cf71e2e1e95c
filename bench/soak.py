"""Soak: a lab's labelling day compressed, on one store (issue 23).

Three labellers in real chromium pages (ana and bob on one `terrainlog label` server, cat on
a second server on the same store), while `terrainlog retrain --every` runs, new logs arrive
by `terrainlog ingest` and `terrainlog predict` writes the model's suggestions for them.
Each labeller presses its terrain key as soon as its page is ready (after a short random
pause), on contact segments of SYNTHETIC hexapod logs (`terrainlog simulate`); the page
itself measures each press, from the keydown to the frame after the next segment's plots
are drawn. Both servers run with the stuck-thread watchdog
(`TERRAINLOG_LABEL_WATCHDOG_S`).

It prints, and writes as JSON (`--json PATH`):
- events pressed vs found per labeller (no loss, no duplicate, no segment labelled by two);
- keypress-to-drawn p50/p95 per slice (`--slice-s`, default 300 s) and the servers' RSS;
- file counts of each table, the faults `store verify` finds at the end, the threads the
  watchdog reported stuck, the exception line of every traceback a server printed (its
  whole output goes to `server-N.log` in the working folder, kept with `--keep`), how long
  each server took to exit after SIGTERM and how many presses a page never had answered.

    python bench/soak.py                     # 30 min on a folder store
    python bench/soak.py --minutes 10
    python bench/soak.py --s3                # on an s3:// store served by moto
    python bench/soak.py --seconds 60 --slice-s 15 --json out.json   # the short variant

No figure is asserted here; tests/web/test_soak_short.py runs the short variant and checks
the counts (lost, duplicated, overlapping, stuck, faults) are zero.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(REPO / "web"))

from terrainlog.label_ui.panels.segment import NOTHING_LEFT  # noqa: E402

LABELLERS = (("ana", "1", "asphalt", 0), ("bob", "3", "ice", 0), ("cat", "5", "grass", 1))
SEGMENTS = "contact"  # about 12 a second of log: enough work for three labellers
RETRAIN_YAML = """\
name: terrain
dataset: {segments: window, folds: 2, channels: [imu]}
candidates:
  - {pipeline: alof-adaboost, params: {n_estimators: 5}}
promotion: {metric: macro_f1, margin: 0.01}
"""

PRESS = """([key]) => {
  const tl = window.__tl;
  const segment = () => (document.getElementById('tl-sync') || {dataset: {}}).dataset.segment;
  const shown = segment(), before = tl.gen, t0 = performance.now();
  window.__soak = {done: false, from: shown};
  function wait() {
    if (tl.gen !== before && tl.drawn === tl.gen && !tl.pending) {
      window.__soak = {done: true, from: shown, to: segment(), ms: tl.drawnAt - t0};
    } else if (performance.now() - t0 > 30000) {
      window.__soak = {done: true, from: shown, to: segment(), ms: null,
        state: JSON.stringify(tl)};
    } else requestAnimationFrame(wait);
  }
  document.documentElement.dispatchEvent(new KeyboardEvent('keydown', {key, bubbles: true}));
  requestAnimationFrame(wait);
}"""
LOOK_AGAIN_S = 5.0  # a labeller whose view is done presses N this often
READY = "() => !!window.__tl && !!window.__tl.gen && window.__tl.drawn === window.__tl.gen"


@dataclass
class Labeller:
    name: str
    key: str
    terrain: str
    server: int
    page: Any = None
    pressing: bool = False
    next_at: float = 0.0
    pressed: list[str] = field(default_factory=list)  # segments each press left
    refused: int = 0  # presses the server answered without moving on (keys waited)
    stuck: list[str] = field(default_factory=list)  # presses the page never answered
    looking: bool = False  # the press in flight is N (looking for new work), not a label
    looks: int = 0  # times N was pressed because the page said its view was done
    times: list[tuple[float, float]] = field(default_factory=list)  # (when, ms)


def run(cmd: list[str], env: dict[str, str], **kw: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, **kw)


def terrainlog(*args: str) -> list[str]:
    return [sys.executable, "-m", "terrainlog", *args]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_moto(env: dict[str, str]) -> tuple[subprocess.Popen[bytes], str]:
    """moto's standalone S3 server on a free loopback port (as tests/conftest.py starts it)."""
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if server.poll() is not None or time.monotonic() > deadline:
                server.kill()
                raise SystemExit("moto's server did not start") from None
            time.sleep(0.1)
    endpoint = f"http://127.0.0.1:{port}"
    env.update(
        AWS_ACCESS_KEY_ID="testing",
        AWS_SECRET_ACCESS_KEY="testing",
        AWS_REGION="us-east-1",
        AWS_ENDPOINT_URL=endpoint,
        TERRAINLOG_S3_LEASE_S="5",
    )
    os.environ.pop("AWS_PROFILE", None)
    env.pop("AWS_PROFILE", None)
    os.environ.update({k: v for k, v in env.items() if k.startswith(("AWS_", "TERRAINLOG_S3"))})
    import boto3

    bucket = f"soak-{uuid.uuid4().hex[:12]}"
    boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1").create_bucket(Bucket=bucket)
    return server, f"s3://{bucket}/store"


def simulate_logs(out: Path, count: int, seconds: float, first_seed: int) -> list[Path]:
    """SYNTHETIC hexapod logs (`terrainlog simulate`, in this process: no start-up each)."""
    from terrainlog.simulate import simulate

    return [
        Path(
            simulate(
                out,
                robot="hexapod",
                duration_s=seconds,
                seed=seed,
                terrains=("asphalt", "ice", "grass"),
            ).bag
        )
        for seed in range(first_seed, first_seed + count)
    ]


def ingest(store: str, bags: list[Path], env: dict[str, str]) -> None:
    done = run(
        terrainlog(
            "ingest", *map(str, bags), "--profile", "sim-hexapod", "--store", store, "--no-progress"
        ),
        env,
    )
    if done.returncode != 0:
        raise SystemExit(f"ingest failed: {done.stdout}{done.stderr}")


class Server:
    """`terrainlog label` with the watchdog on, its output kept."""

    def __init__(self, store: str, env: dict[str, str], watchdog_s: float) -> None:
        self.port = free_port()
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            terrainlog("label", "--store", store, "--segments", SEGMENTS, "--port", str(self.port)),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**env, "TERRAINLOG_LABEL_WATCHDOG_S": str(watchdog_s)},
        )
        assert self.process.stdout is not None
        self.url = ""

    def wait_started(self) -> Server:
        assert self.process.stdout is not None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = self.process.stdout.readline()
            if not line:
                raise SystemExit("terrainlog label exited:\n" + "".join(self.lines))
            self.lines.append(line)
            if line.startswith("terrainlog label:") and " at http" in line:
                self.url = line.rsplit(" at ", 1)[1].strip()
                break
        else:
            raise SystemExit("terrainlog label did not start")
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line)

    def rss_mb(self) -> float:
        try:
            text = Path(f"/proc/{self.process.pid}/status").read_text()
        except OSError:
            return float("nan")
        kb = next(int(line.split()[1]) for line in text.splitlines() if line.startswith("VmRSS"))
        return kb / 1024

    def stop(self) -> float:
        """SIGTERM; seconds until it exited (inf: still running after 30 s, then killed)."""
        started = time.monotonic()
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return float("inf")
        self._reader.join(timeout=5)
        return time.monotonic() - started

    def stuck_reports(self) -> list[str]:
        return [line.strip() for line in self.lines if "watchdog: thread" in line]


def raised(lines: list[str]) -> list[str]:
    """The exception line of each traceback in a server's output (the first line after
    "Traceback (most recent call last):" that is not indented)."""
    out = []
    for at, line in enumerate(lines):
        if line.startswith("Traceback (most recent call last)"):
            last = next((t for t in lines[at + 1 :] if t.strip() and not t[0].isspace()), "?")
            out.append(last.strip())
    return out


def arrivals(  # noqa: PLR0917
    store: str,
    bags: list[Path],
    run_id: str,
    every_s: float,
    env: dict[str, str],
    stop: threading.Event,
    log: list[str],
) -> None:
    """A new log every `every_s`: ingest it, then the model's suggestions for it."""
    for bag in bags:
        if stop.wait(every_s):
            return
        started = time.monotonic()
        ingest(store, [bag], env)
        done = run(
            terrainlog("predict", "--store", store, "--run", run_id, bag.name, "--no-progress"), env
        )
        log.append(
            f"{time.strftime('%H:%M:%S')} ingest+predict {bag.name}: exit {done.returncode} "
            f"in {time.monotonic() - started:.1f} s"
        )


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def table_files(store: str, env: dict[str, str]) -> dict[str, dict[str, int]]:
    """Per table: its data files and its _delta_log entries."""
    counts: dict[str, dict[str, int]] = {}
    if store.startswith("s3://"):
        import boto3

        bucket, prefix = store[5:].split("/", 1)
        client = boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"], region_name="us-east-1")
        pages = client.get_paginator("list_objects_v2").paginate(
            Bucket=bucket, Prefix=f"{prefix}/tables/"
        )
        keys = [o["Key"] for page in pages for o in page.get("Contents", [])]
        for key in keys:
            table, rest = key[len(prefix) + 8 :].split("/", 1)
            entry = counts.setdefault(table, {"data": 0, "log": 0})
            if rest.startswith("_delta_log/"):
                entry["log"] += 1
            elif rest.endswith(".parquet"):
                entry["data"] += 1
        return counts
    for table in sorted((Path(store) / "tables").iterdir()):
        data = sum(1 for p in table.rglob("*.parquet") if "_delta_log" not in p.parts)
        log = (
            sum(1 for _ in (table / "_delta_log").iterdir())
            if (table / "_delta_log").is_dir()
            else 0
        )
        counts[table.name] = {"data": data, "log": log}
    return counts


def check_events(store: str, labellers: list[Labeller], env: dict[str, str]) -> dict[str, Any]:
    os.environ.update({k: v for k, v in env.items() if k.startswith(("AWS_", "TERRAINLOG_"))})
    import pyarrow.compute as pc

    from terrainlog.labels.events import read_events
    from terrainlog.store import Store

    events = read_events(Store.open(store))
    human = events.filter(pc.equal(events.column("origin"), "human")).to_pylist()
    by_author: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    authors_of: dict[str, set[str]] = collections.defaultdict(set)
    for event in human:
        by_author[event["author"]][event["segment_id"]] += 1
        authors_of[event["segment_id"]].add(event["author"])
    out: dict[str, Any] = {"per_labeller": {}}
    for who in labellers:
        found = by_author[who.name]
        pressed = collections.Counter(who.pressed)
        unanswered = set(who.stuck)
        out["per_labeller"][who.name] = {
            "pressed": sum(pressed.values()),
            "found": sum(found.values()),
            "lost": sum((pressed - found).values()),
            "duplicated": sum(n - 1 for n in found.values() if n > 1),
            "unexpected": sum(n for s, n in (found - pressed).items() if s not in unanswered),
            "refused": who.refused,
            "unanswered": len(who.stuck),
            "looks_for_work": who.looks,
        }
    out["model_events"] = events.num_rows - len(human)
    out["segments_by_two"] = sorted(s for s, who in authors_of.items() if len(who) > 1)
    out["events_on_segments_by_two"] = [
        (e["segment_id"], e["author"], str(e["time"]))
        for e in human
        if e["segment_id"] in set(out["segments_by_two"])
    ]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    how_long = parser.add_mutually_exclusive_group()
    how_long.add_argument("--minutes", type=float, default=30.0)
    how_long.add_argument("--seconds", type=float)
    parser.add_argument("--slice-s", type=float, default=300.0, help="figures per slice")
    parser.add_argument("--s3", action="store_true", help="an s3:// store served by moto")
    parser.add_argument("--logs", type=int, default=3, help="logs in the store at the start")
    parser.add_argument("--log-s", type=float, default=60.0, help="simulated seconds a log")
    parser.add_argument("--arrive-s", type=float, default=120.0, help="a new log this often")
    parser.add_argument("--retrain-every", default="60s")
    parser.add_argument("--pause-s", type=float, default=0.5, help="most a labeller waits")
    parser.add_argument("--watchdog-s", type=float, default=10.0)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--keep", action="store_true", help="keep the working folder")
    args = parser.parse_args()
    duration_s = args.seconds if args.seconds is not None else args.minutes * 60
    work = Path(tempfile.mkdtemp(prefix="terrainlog-soak-"))
    env = {**os.environ, "TERRAINLOG_S3_CACHE": str(work / "s3-cache")}
    env.pop("TERRAINLOG_STORE", None)
    moto = None
    if args.s3:
        moto, store = start_moto(env)
    else:
        store = str(work / "store")
    arriving = max(1, int(duration_s // args.arrive_s) + 1)
    print(
        f"soak: {duration_s:.0f} s on {'s3 (moto)' if args.s3 else 'a folder store'}; "
        f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores",
        flush=True,
    )
    setup = time.monotonic()
    first = simulate_logs(work / "sim", args.logs, args.log_s, 1)
    later = simulate_logs(work / "sim", arriving, args.log_s, 100)
    ingest(store, first, env)
    servers = [Server(store, env, args.watchdog_s), Server(store, env, args.watchdog_s)]
    (work / "retrain.yaml").write_text(RETRAIN_YAML)
    done = run(
        terrainlog(
            "retrain",
            "--store",
            store,
            "--config",
            str(work / "retrain.yaml"),
            "--json",
            "--no-progress",
        ),
        env,
    )
    if done.returncode != 0:
        raise SystemExit(f"the first retrain failed: {done.stdout}{done.stderr}")
    run_id = str(json.loads(done.stdout)["current_run"])
    retrain = subprocess.Popen(
        terrainlog(
            "retrain",
            "--store",
            store,
            "--config",
            str(work / "retrain.yaml"),
            "--every",
            args.retrain_every,
            "--no-progress",
        ),
        stdout=(work / "retrain.out").open("w"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    for server in servers:
        server.wait_started()
    labellers = [Labeller(*spec) for spec in LABELLERS]
    from harness import browser, open_ui

    arrival_log: list[str] = []
    stop = threading.Event()
    feeder = threading.Thread(
        target=arrivals,
        args=(store, later, run_id, args.arrive_s, env, stop, arrival_log),
        daemon=True,
    )
    slices: list[dict[str, Any]] = []
    with browser() as chromium:
        for who in labellers:
            who.page = open_ui(chromium, servers[who.server].url, author=who.name)
        print(f"soak: set up in {time.monotonic() - setup:.0f} s; pressing", flush=True)
        feeder.start()
        begin = time.monotonic()
        slice_end = begin + args.slice_s
        slice_start_times: dict[str, int] = {w.name: 0 for w in labellers}
        while True:
            now = time.monotonic()
            if now >= slice_end or now >= begin + duration_s:
                slices.append(summarise_slice(len(slices), labellers, slice_start_times, servers))
                print_slice(slices[-1])
                slice_start_times = {w.name: len(w.times) for w in labellers}
                slice_end = now + args.slice_s
                if now >= begin + duration_s:
                    break
            for who in labellers:
                step(who, now, args.pause_s)
            time.sleep(0.02)
        for who in labellers:  # let a press in flight finish
            deadline = time.monotonic() + 30
            while who.pressing and time.monotonic() < deadline:
                step(who, time.monotonic(), 1e9)
                time.sleep(0.05)
            who.page.close()
    stop.set()
    feeder.join(timeout=300)
    retrain.send_signal(signal.SIGTERM)
    try:
        retrain.wait(timeout=120)
    except subprocess.TimeoutExpired:
        retrain.kill()
    stuck = [line for s in servers for line in s.stuck_reports()]
    exits = [s.stop() for s in servers]
    failures = []  # what the servers printed of failures (a key's action that raised, ...)
    for number, server in enumerate(servers):
        (work / f"server-{number}.log").write_text("".join(server.lines))
        failures += raised(server.lines)
    checked = check_events(store, labellers, env)
    verify = run(terrainlog("store", "verify", "--store", store, "--json", "--no-progress"), env)
    try:
        faults = json.loads(verify.stdout)["faults"]
    except (ValueError, KeyError):
        faults = [{"code": "verify-output", "message": verify.stdout + verify.stderr}]
    files = table_files(store, env)
    result = {
        "store": "s3" if args.s3 else "folder",
        "duration_s": duration_s,
        "load_at_end": os.getloadavg(),
        "slices": slices,
        "events": checked,
        "table_files": files,
        "verify_faults": faults,
        "stuck_threads": stuck,
        "server_failures": failures,
        "exit_after_sigterm_s": exits,
        "arrivals": arrival_log,
        "retrain_cycles": retrain_cycles((work / "retrain.out").read_text()),
    }
    print_result(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1, default=str))
    if moto is not None:
        moto.terminate()
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"soak: kept {work}")


def retrain_cycles(text: str) -> dict[str, int]:
    """What `retrain --every` printed: cycles that did work, had none, or failed."""
    lines = text.splitlines()
    return {
        "did_work": sum(1 for line in lines if line.startswith("retrain ") and " on " in line),
        "nothing_to_do": sum(1 for line in lines if "nothing to do" in line),
        "failed": sum(1 for line in lines if "error" in line.lower() or "failed" in line),
    }


def step(who: Labeller, now: float, pause_s: float) -> None:
    """Start a press when the page is ready, or collect the one in flight."""
    page = who.page
    if who.pressing:
        answer = page.evaluate("() => window.__soak")
        if not answer or not answer.get("done"):
            return
        who.pressing = False
        who.next_at = now + random.uniform(0.05, pause_s)
        if who.looking:  # looked for new work: look again in a while (or label what came)
            who.looking = False
            who.next_at = now + LOOK_AGAIN_S
            return
        if answer.get("ms") is None:
            who.stuck.append(answer["from"])
            print(
                f"soak: {who.name}'s press on {answer['from']} unanswered in 30 s: "
                f"{answer.get('state')}",
                flush=True,
            )
        elif answer["to"] == answer["from"]:
            who.refused += 1  # answered without moving on: no label (the key waited)
        else:
            who.pressed.append(answer["from"])
            who.times.append((now, float(answer["ms"])))
        return
    if now < who.next_at or not page.evaluate(READY + " && !window.__tl.pending"):
        return
    if page.evaluate("(t) => document.body.innerText.includes(t)", NOTHING_LEFT):
        # every segment in view done: as a person would, look again (N) in a while
        who.looks += 1
        who.looking = True
        page.evaluate(PRESS, ["n"])
    else:
        page.evaluate(PRESS, [who.key])
    who.pressing = True


def summarise_slice(
    index: int, labellers: list[Labeller], starts: dict[str, int], servers: list[Server]
) -> dict[str, Any]:
    times = [ms for w in labellers for _, ms in w.times[starts[w.name] :]]
    return {
        "slice": index,
        "presses": len(times),
        "p50_ms": percentile(times, 0.5),
        "p95_ms": percentile(times, 0.95),
        "rss_mb": [round(s.rss_mb(), 1) for s in servers],
        "load": round(os.getloadavg()[0], 2),
    }


def print_slice(s: dict[str, Any]) -> None:
    print(
        f"slice {s['slice']:>2}: {s['presses']:>4} presses · keypress-to-drawn p50 "
        f"{s['p50_ms']:.0f} ms p95 {s['p95_ms']:.0f} ms · server RSS "
        + " / ".join(f"{r:.0f}" for r in s["rss_mb"])
        + f" MB · load {s['load']:.1f}",
        flush=True,
    )


def print_result(r: dict[str, Any]) -> None:
    print("\nevents (human) pressed vs found:")
    for name, c in r["events"]["per_labeller"].items():
        print(
            f"  {name}: pressed {c['pressed']} found {c['found']} · lost {c['lost']} · "
            f"duplicated {c['duplicated']} · unexpected {c['unexpected']} · "
            f"refused {c['refused']} · unanswered {c['unanswered']} · "
            f"looked for new work {c.get('looks_for_work', 0)} times (its view all done)"
        )
    print(f"  segments labelled by two labellers: {len(r['events']['segments_by_two'])}")
    print(f"  model events: {r['events']['model_events']}")
    slices = r["slices"]
    if len(slices) >= 2 and slices[0]["p95_ms"] == slices[0]["p95_ms"]:
        print(f"p95 last/first slice: {slices[-1]['p95_ms'] / slices[0]['p95_ms']:.2f}x")
    print(
        "table files (data / _delta_log): "
        + ", ".join(f"{t} {c['data']}/{c['log']}" for t, c in r["table_files"].items())
    )
    print(f"store verify faults: {len(r['verify_faults'])}")
    for fault in r["verify_faults"][:10]:
        print(f"  {fault}")
    print(f"failures the servers printed: {len(r['server_failures'])}")
    for line in r["server_failures"][:10]:
        print(f"  {line}")
    print(f"threads stuck > watchdog: {len(r['stuck_threads'])}")
    for line in r["stuck_threads"][:10]:
        print(f"  {line}")
    print(
        "servers exited after SIGTERM in: "
        + ", ".join(f"{s:.2f} s" for s in r["exit_after_sigterm_s"])
    )
    print(f"retrain --every: {r['retrain_cycles']}; new logs: {len(r['arrivals'])}")
    for line in r["arrivals"]:
        print(f"  {line}")


if __name__ == "__main__":
    main()
