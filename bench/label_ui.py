"""Labelling UI: keypress to the next segment's plots drawn, in the real browser.

A 3 h log of 10 signals (one field each, in 7 of the profile vocabulary's channels) at
200 Hz (21.6 M samples) is written once as a
CSV run with its own profile, ingested into a store with 2.56 s windows, and cached under
bench/out/label_ui_cache/ (made once; the time it took is printed and kept in the JSON).
Then `terrainlog label`'s app runs in this process with every channel plotted (one plot
per channel and unit: 10 plots), Debian's
chromium presses "n", and the page itself measures from the keydown to the frame after every
plot holds the next segment's data (the moment keys act again):

- warm: the log is open and its path and whole-log strip are cached; each press as soon
  as the page is ready and the server has heard so (a labeller flipping through segments:
  the 3D view waits until the page stays on one, `SCENE_PAUSE_S`); how long the server takes
  to hear it is printed: a key pressed before is refused. Every timed press must move to
  the next segment (a refused key is an error, not a fast answer);
- warm, looked at: 600 ms on each segment before the next press, so the 3D view follows
  every segment (its markers and camera move, and the page renders it) before the key;
- cold: the first segment of a log: before each press the app's log views are dropped
  (open logs, paths, whole-log strips), as when a labeller moves to another log.

- open: from the server's start (store opened, queue read, app made: what `terrainlog
  label` does after its imports) to the page's first segment drawn, for each of `--opens`
  servers (chromium is started once, before); also its server's share, from the start to
  the app serving (store opened, queue read, app made);
- first of a log: each other log's first segment opened as a strip click or search hit
  does (`ClientView.open_segment`), on a server that has not shown that log yet, timed from
  the call to the page having drawn it (Python's clock, polled on each animation frame);
- jump back: after each of those, a random segment of the longest log.

`--segments N` makes (and caches) a store of about N segments instead: one `--hours` log
and `--short-logs` (7) logs of 10 minutes, cut into windows of the length that gives N
(10^5 over 1 h + 7 x 10 min: windows of 0.102 s, made in about 15 s). `--load` runs every
phase again beside a CPU hog (one busy loop per core). `--baseline-rev REV` runs the same
phases with the UI of commit REV (a `git worktree` of it in a temp dir, this script run in a
child process with PYTHONPATH on it, the worktree removed after), in the same run and on the
same store, quiet and loaded, and prints the ratios new/old (REV 59db470: the UI before
issue 25).

It also counts the messages the server sends per switch (by type and the fields an update
sets, with their payload). Goal: switches under 200 ms at p95 (a warm one under 100 ms, a
first of a log under 300 ms, quiet), the page usable within 3 s on 10^5 segments. The load
average is printed beside the figures (the machine is shared; figures on a loaded machine
are slower). No timing is asserted; a timed press that does not move on stops the bench.

    python bench/label_ui.py [--hours 3] [--presses 40] [--looking 15] [--cold 10]
        [--opens 3] [--segments N [--short-logs 7]] [--load] [--baseline-rev REV]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import OUT, REPO, machine, print_table, write_json

RATE_HZ = 200
# Ten signals (one column each) in the profile vocabulary's channels: (channel, field, unit).
SIGNALS = (
    ("imu", "linear_acceleration.x", "m/s^2"),
    ("imu", "angular_velocity.z", "rad/s"),
    ("wheels", "left.current", "A"),
    ("wheels", "left.linear_speed", "m/s"),
    ("wrench", "lf.force.z", "N"),
    ("joints", "lf_knee.position", "rad"),
    ("joints", "lf_knee.effort", "N*m"),
    ("taxels", "lf.normal_0", "N"),
    ("leg_accel", "lf.z", "m/s^2"),
    ("travel", "distance", "m"),
)
CHANNELS = len(SIGNALS)
PROFILE = """\
name: bench-ui-10ch
robot: bench
description: ten one-field signals at 200 Hz in one CSV (the label UI benchmark)
format: csv
rate_hz: 200
csv:
  files:
    sig:
      pattern: 'sig_(?P<run>\\d+)\\.csv'
      required: true
      time: {column: time, unit: s}
channels:
CHANNELS
segments:
  - kind: window
    length_s: 2.56
    stride_s: 2.56
"""


def _profile_text() -> str:
    lines: list[str] = []
    for channel in dict.fromkeys(c for c, _f, _u in SIGNALS):
        lines += [f"  {channel}:", "    from: {file: sig}", "    fields:"]
        lines += [
            f"      {field}: {{column: c{i}, unit: '{unit}'}}"
            for i, (c, field, unit) in enumerate(SIGNALS)
            if c == channel
        ]
    return PROFILE.replace("CHANNELS", "\n".join(lines))


def _write_run(path: Path, seconds: float, seed: int) -> None:
    """One CSV run of the ten signals, `seconds` long at RATE_HZ."""
    n = int(seconds * RATE_HZ)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    with path.open("w") as out:
        out.write("time," + ",".join(f"c{i}" for i in range(CHANNELS)) + "\n")
        step = 200_000
        for lo in range(0, n, step):
            hi = min(lo + step, n)
            tt = t[lo:hi]
            cols = [
                np.sin(tt * (0.3 + i)) + 0.05 * rng.standard_normal(hi - lo)
                for i in range(CHANNELS)
            ]
            block = np.column_stack([tt, *cols])
            np.savetxt(out, block, fmt="%.5f", delimiter=",")


SHORT_LOG_S = 600.0  # the short logs of a `--segments` store: 10 min each


def make_store(
    cache: Path, hours: float, segments: int = 0, short_logs: int = 0
) -> tuple[Path, float]:
    """The cached store (made on first use); seconds it took to make (0 when cached).

    With `segments`, the store has one `hours` log and `short_logs` logs of SHORT_LOG_S,
    cut into windows of the length that gives about `segments` segments in all (10^5 over
    1 h + 7 x 10 min: 0.102 s windows, about 20 samples each)."""
    from terrainlog.cli import main as cli

    name = f"{hours:g}h" + (f"-{segments}seg-{short_logs}logs" if segments else "")
    root = cache / f"store-{name}"
    if (root / "terrainlog-store.json").is_file():
        return root, 0.0
    started = time.perf_counter()
    runs = cache / f"runs-{name}" / "flat"
    runs.mkdir(parents=True, exist_ok=True)
    _write_run(runs / "sig_01.csv", hours * 3600, 7)
    for k in range(short_logs if segments else 0):
        _write_run(runs / f"sig_{k + 2:02d}.csv", SHORT_LOG_S, 8 + k)
    text = _profile_text()
    if segments:
        total_s = hours * 3600 + (short_logs * SHORT_LOG_S)
        length = max(round(total_s / segments, 4), 2 / RATE_HZ)
        text = text.replace("length_s: 2.56", f"length_s: {length}")
        text = text.replace("stride_s: 2.56", f"stride_s: {length}")
    profile = cache / f"bench-ui-10ch-{name}.yaml"
    profile.write_text(text)
    code = cli(
        ["ingest", str(runs), "--profile", str(profile), "--store", str(root), "--no-progress"]
    )
    assert code == 0, "ingest failed"
    return root, time.perf_counter() - started


PRESS = """() => new Promise(resolve => {
  const tl = window.__tl, before = tl.gen;
  const segment = () => (document.getElementById('tl-sync') || {dataset: {}}).dataset.segment;
  const shown = segment();
  const t0 = performance.now();
  function wait() {
    if (tl.gen !== before && tl.drawn === tl.gen && !tl.pending)
      resolve([tl.drawnAt - t0, tl.genAt - t0, segment() !== shown]);
    else if (performance.now() - t0 > 20000)  // stuck: say where
      resolve({gen: tl.gen, before: before, drawn: tl.drawn, pending: tl.pending,
        ignored: tl.ignored, sync: (document.getElementById('tl-sync') || {}).outerHTML,
        charts: Object.entries((window.__viserTestpoints || {}).uplots || {}).map(
          ([k, v]) => [k, v.chart.__tlBandKey, v.chart.data[0] && v.chart.data[0][0],
            v.chart.bbox.width, v.chart.bbox.height])});
    else requestAnimationFrame(wait);
  }
  document.documentElement.dispatchEvent(new KeyboardEvent('keydown', {key: 'n', bubbles: true}));
  requestAnimationFrame(wait);
})"""


def press(page: object) -> tuple[float, float]:
    """Press N; (keydown to plots drawn, keydown to the answer in the page) in ms. A press
    the server answered without moving on (a refused key) is an error: its answer would be
    timed as if it were a switch."""
    result = page.evaluate(PRESS)  # type: ignore[attr-defined]
    if isinstance(result, dict):
        raise RuntimeError(f"the page did not draw the next segment within 20 s: {result}")
    if not result[2]:
        raise RuntimeError("the server answered N without moving to the next segment")
    return float(result[0]), float(result[1])


def server_heard_ack(view: object, timeout_s: float = 5.0) -> float:
    """Wait until the server has the page's acknowledgement of what it shows (its keys act);
    the ms that took after the page was ready. A key the server gets before it is refused
    (`ClientView.keys_ready`), and its answer must not be timed as a switch."""
    t0 = time.perf_counter()
    while not view.keys_ready():  # type: ignore[attr-defined]
        if time.perf_counter() - t0 > timeout_s:
            raise RuntimeError("the server never heard the page's acknowledgement")
        time.sleep(0.001)
    return (time.perf_counter() - t0) * 1e3


def _payload_bytes(value: object) -> int:
    """About what a message's fields weigh on the wire (arrays and text)."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, dict):
        return sum(_payload_bytes(v) for v in value.values())
    if isinstance(value, list | tuple):
        return sum(_payload_bytes(v) for v in value)
    return len(value) if isinstance(value, str | bytes) else 8


def count_messages(view: object, counts: dict[str, list[int]]) -> None:
    """Count what the server sends `view`'s page into `counts["PHASE:TYPE[fields]"]` as
    [messages, bytes]: by message type and the fields an update sets, per `PHASE[0]`."""
    connection = view.client._websock_connection  # type: ignore[attr-defined]
    send = connection.queue_message

    def spy(message: object) -> None:
        fields = vars(message)
        what = type(message).__name__.removesuffix("Message")
        updates = fields.get("updates")
        if isinstance(updates, dict):
            what += "[" + ",".join(sorted(updates)) + "]"
        tally = counts.setdefault(f"{PHASE[0]}:{what}", [0, 0])
        tally[0] += 1
        tally[1] += _payload_bytes(fields)
        send(message)

    connection.queue_message = spy


LOOK_MS = 600  # how long a labeller looks at a segment before the next key (`looking`)
PHASE = ["setup"]  # which presses the counted messages belong to
READY = "() => !!window.__tl && !!window.__tl.gen && window.__tl.drawn === window.__tl.gen"


def _hog() -> None:  # pragma: no cover - a busy loop in a process of its own
    while True:
        pass


def start_hog() -> list[Any]:
    """One busy-looping process per core (the loaded phase)."""
    import multiprocessing

    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(os.cpu_count() or 1)]
    for hog in hogs:
        hog.start()
    return hogs


def stop_hog(hogs: list[Any]) -> None:
    for hog in hogs:
        hog.terminate()
    for hog in hogs:
        hog.join()


def navigate(page: Any, view: Any, segment_id: str) -> float:
    """Open `segment_id` in `view` as a strip click or search hit does; ms from the call to
    the page having drawn it (the Python clock, polled on each animation frame)."""
    page.wait_for_function(READY + " && !window.__tl.pending", timeout=60_000)
    server_heard_ack(view, 30.0)
    before = str(page.evaluate("() => window.__tl.gen"))
    t0 = time.perf_counter()
    view.open_segment(segment_id)
    page.wait_for_function(
        READY + f" && !window.__tl.pending && window.__tl.gen !== {json.dumps(before)}",
        timeout=60_000,
    )
    elapsed = (time.perf_counter() - t0) * 1e3
    shown = page.evaluate("() => document.getElementById('tl-sync').dataset.segment")
    if shown != segment_id:
        raise RuntimeError(f"asked for {segment_id}, the page shows {shown}")
    return elapsed


def run_phases(
    root: Path, args: argparse.Namespace, messages: dict[str, list[int]]
) -> dict[str, Any]:
    """Every phase on the store at `root` with the UI importable now (this tree or, in a
    child process, `--tree`): open time (`--opens` servers), warm, looked at, cold, first of a
    log and jump back to the long log; ms per event."""
    from harness import browser, close_webgl_notice, free_port

    from terrainlog.label_ui.app import LabelApp, wait_for_clients
    from terrainlog.label_ui.queue import SegmentQueue
    from terrainlog.label_ui.session import LabelSession
    from terrainlog.label_ui.views import LogViews
    from terrainlog.store import Store

    out: dict[str, Any] = {
        k: []
        for k in ("serving", "open", "warm", "warm_answer", "looking", "cold", "first", "jump")
    }
    out["ack"] = []
    with browser() as chromium:
        for round_ in range(args.opens):
            t0 = time.perf_counter()  # what `terrainlog label` does after its imports
            store = Store.open(root)
            app = LabelApp(
                LabelSession(store, SegmentQueue.open(store, kind="window")),
                LogViews(store),
                port=free_port(),
                author="bench",
            )
            out["serving"].append((time.perf_counter() - t0) * 1e3)  # the server's share
            page = chromium.new_page(viewport={"width": 1600, "height": 1000})
            try:
                page.goto(app.url)
                page.wait_for_function(READY, timeout=180_000)
                out["open"].append((time.perf_counter() - t0) * 1e3)
                close_webgl_notice(page)
                (view,) = wait_for_clients(app, 1, timeout_s=60)
                if round_ == 0:
                    count_messages(view, messages)
                app.prewarmed.join()  # the paths and whole-log strips, computed at start
                for channel, box in view._channel_boxes.items():  # all ten plotted
                    box.value = True
                    view.shown_channels[channel] = True
                view.step(1)
                wait_ready(page, 60)
                if round_ == 0:
                    _presses(page, view, app, args, out)
                _first_and_jump(page, view, app, out, seed=round_)
                out["plots"] = len(view._plots)
                out["segments"] = len(app.queue)
            finally:
                page.close()
                app.stop()
    return out


def wait_ready(page: Any, timeout_s: float = 20.0) -> None:
    page.wait_for_function(READY + " && !window.__tl.pending", timeout=timeout_s * 1000)


def _presses(page: Any, view: Any, app: Any, args: argparse.Namespace, out: dict[str, Any]) -> None:
    PHASE[0] = "warm"
    for _ in range(args.presses):
        wait_ready(page)
        out["ack"].append(server_heard_ack(view))
        total, answered = press(page)
        out["warm"].append(total)
        out["warm_answer"].append(answered)
    PHASE[0] = "looking"
    for _ in range(args.looking):
        wait_ready(page)
        page.wait_for_timeout(LOOK_MS)  # the 3D view follows (SCENE_PAUSE_S)
        server_heard_ack(view)
        out["looking"].append(press(page)[0])
    PHASE[0] = "cold"
    for _ in range(args.cold):
        wait_ready(page)
        app.views.drop_caches()
        server_heard_ack(view)
        out["cold"].append(press(page)[0])
    PHASE[0] = "other"


def _first_and_jump(page: Any, view: Any, app: Any, out: dict[str, Any], seed: int) -> None:
    """Each other log's first segment in turn (first of a log: this server has not shown
    it), each followed by a jump back to a random segment of the longest log."""
    by_log: dict[str, list[str]] = {}
    for row in app.queue.rows:
        by_log.setdefault(row.log_id, []).append(row.segment_id)
    longest = max(by_log, key=lambda log: len(by_log[log]))
    rng = np.random.default_rng(seed)
    for log_id, ids in by_log.items():
        if log_id == longest:
            continue
        out["first"].append(navigate(page, view, ids[0]))
        back = by_log[longest][int(rng.integers(len(by_log[longest])))]
        out["jump"].append(navigate(page, view, back))


def p95(values: list[float]) -> float:
    """The nearest-rank 95th percentile (the largest of fewer than 20 values)."""
    return sorted(values)[max(math.ceil(0.95 * len(values)) - 1, 0)]


def _stats(values: list[float]) -> tuple[float, float]:
    return (statistics.median(values), p95(values)) if values else (float("nan"), float("nan"))


PHASES = (
    ("serving", "open: server start to serving (store, queue, app)"),
    ("open", "open: server start to first segment drawn"),
    ("warm", "warm: next segment drawn"),
    ("looking", f"warm, {LOOK_MS} ms looked at each"),
    ("cold", "cold: next segment, caches dropped"),
    ("first", "first segment of another log"),
    ("jump", "jump back to the long log"),
)


def run_baseline(rev: str, root: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The same phases with the UI of `rev` (a worktree of it in a temp dir), in a child
    process of this script; removed after."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev],
            check=True,
            capture_output=True,
        )
        try:
            result = Path(tmp) / "result.json"
            env = dict(os.environ, PYTHONPATH=str(tree))
            command = [sys.executable, __file__, "--tree", str(tree), "--child-json", str(result)]
            command += ["--store", str(root), "--opens", str(args.opens)]
            command += ["--presses", str(args.presses), "--looking", str(args.looking)]
            command += ["--cold", str(args.cold)]
            subprocess.run(command, check=True, env=env)
            return dict(json.loads(result.read_text()))
        finally:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                check=False,
                capture_output=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--hours", type=float, default=3.0)
    parser.add_argument("--segments", type=int, default=0, help="a store of about N segments")
    parser.add_argument("--short-logs", type=int, default=7, help="short logs (with --segments)")
    parser.add_argument("--presses", type=int, default=40)
    parser.add_argument("--cold", type=int, default=10)
    parser.add_argument("--opens", type=int, default=3, help="servers started (open time)")
    parser.add_argument(
        "--looking", type=int, default=15, help="presses after looking 0.6 s at each segment"
    )
    parser.add_argument("--load", action="store_true", help="also a phase beside a CPU hog")
    parser.add_argument("--baseline-rev", help="also the UI of this commit (e.g. 59db470)")
    parser.add_argument("--tree", help=argparse.SUPPRESS)  # a child: the UI of this tree
    parser.add_argument("--child-json", help=argparse.SUPPRESS)
    parser.add_argument("--store", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.tree:
        sys.path[:0] = [args.tree, str(Path(args.tree) / "web")]
        import terrainlog

        tree = Path(args.tree).resolve()
        assert tree in Path(terrainlog.__file__).resolve().parents, terrainlog.__file__
        result = run_phases(Path(args.store), args, {})
        Path(args.child_json).write_text(json.dumps(result))
        return
    sys.path.insert(0, str(REPO / "web"))
    cache = OUT / "label_ui_cache"
    cache.mkdir(parents=True, exist_ok=True)
    root, made_s = make_store(cache, args.hours, args.segments, args.short_logs)
    messages: dict[str, list[int]] = {}
    runs: dict[str, dict[str, Any]] = {}
    loads: dict[str, tuple[float, ...]] = {}
    for condition in ("quiet", "loaded") if args.load else ("quiet",):
        hogs = start_hog() if condition == "loaded" else []
        try:
            runs[f"new/{condition}"] = run_phases(root, args, messages if not runs else {})
            if args.baseline_rev:
                runs[f"old/{condition}"] = run_baseline(args.baseline_rev, root, args)
            loads[condition] = os.getloadavg()
        finally:
            stop_hog(hogs)
    first = runs["new/quiet"]
    rows = []
    for condition in loads:
        new = runs[f"new/{condition}"]
        old = runs.get(f"old/{condition}")
        for key, title in PHASES:
            if not new[key]:
                continue
            n50, n95 = _stats(new[key])
            row: list[Any] = [f"{title} ({condition})", len(new[key]), n50, n95]
            if old is not None:
                o50, o95 = _stats(old[key])
                row += [o50, o95, n50 / o50, n95 / o95]
            rows.append(tuple(row))
    head = ["phase", "n", "p50 ms", "p95 ms"]
    if args.baseline_rev:
        head += [
            f"{args.baseline_rev} p50",
            f"{args.baseline_rev} p95",
            "p50 new/old",
            "p95 new/old",
        ]
    print_table(
        f"Labelling UI in chromium: {first['segments']:,} window segments, {first['plots']} plots "
        f"of {CHANNELS} signals at {RATE_HZ} Hz; load average "
        + "; ".join(f"{c}: " + " ".join(f"{x:.2f}" for x in la) for c, la in loads.items()),
        head,
        rows,
    )
    if first["ack"]:
        print(
            f"warm: the server had the page's acknowledgement {statistics.median(first['ack']):.1f}"
            f" ms (median; p95 {p95(first['ack']):.1f} ms) after the page was ready"
        )
    counts = {
        "warm": len(first["warm"]),
        "looking": len(first["looking"]),
        "cold": len(first["cold"]),
    }
    per_switch = {
        phase: sorted(
            (
                (k.split(":", 1)[1], n / presses, size / presses / 1e3)
                for k, (n, size) in messages.items()
                if k.startswith(phase + ":")
            ),
            key=lambda row: -row[2],
        )
        for phase, presses in counts.items()
        if presses
    }
    for phase, rows_of in per_switch.items():
        print_table(
            f"messages the server sent per {phase} switch",
            ["message", "per switch", "kB per switch"],
            rows_of,
        )
    print(
        f"store: {'cached' if made_s == 0 else f'made in {made_s:.0f} s'} at {root} "
        "(CSV written, ingested)"
    )
    write_json(
        "label_ui",
        {
            "machine": machine(),
            "hours": args.hours,
            "segments": first["segments"],
            "plots": first["plots"],
            "store_made_s": made_s,
            "baseline_rev": args.baseline_rev,
            "runs": runs,
            "load_average": loads,
            "messages_per_switch": per_switch,
        },
    )


if __name__ == "__main__":
    main()
