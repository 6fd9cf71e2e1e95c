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

It also counts the messages the server sends per switch (by type and the fields an update
sets, with their payload). Goal: under 200 ms at p95 for each. The load average is printed
beside the figures (the machine is shared; figures on a loaded machine are slower). No
timing is asserted; a timed press that does not move on stops the bench.

    python bench/label_ui.py [--hours 3] [--presses 40] [--looking 15] [--cold 10]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _common import OUT, REPO, machine, print_table, write_json

sys.path.insert(0, str(REPO / "web"))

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


def make_store(cache: Path, hours: float) -> tuple[Path, float]:
    """The cached store (made on first use); seconds it took to make (0 when cached)."""
    from terrainlog.cli import main as cli

    root = cache / f"store-{hours:g}h"
    if (root / "terrainlog-store.json").is_file():
        return root, 0.0
    started = time.perf_counter()
    runs = cache / f"runs-{hours:g}h" / "flat"
    runs.mkdir(parents=True, exist_ok=True)
    n = int(hours * 3600 * RATE_HZ)
    rng = np.random.default_rng(7)
    t = np.arange(n) / RATE_HZ
    with (runs / "sig_01.csv").open("w") as out:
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
    profile = cache / "bench-ui-10ch.yaml"
    profile.write_text(_profile_text())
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--hours", type=float, default=3.0)
    parser.add_argument("--presses", type=int, default=40)
    parser.add_argument("--cold", type=int, default=10)
    parser.add_argument(
        "--looking", type=int, default=15, help="presses after looking 0.6 s at each segment"
    )
    args = parser.parse_args()

    from harness import browser, free_port, open_ui, wait_ready

    from terrainlog.label_ui.app import LabelApp, wait_for_clients
    from terrainlog.label_ui.queue import SegmentQueue
    from terrainlog.label_ui.session import LabelSession
    from terrainlog.label_ui.views import LogViews
    from terrainlog.store import Store

    cache = OUT / "label_ui_cache"
    cache.mkdir(parents=True, exist_ok=True)
    root, made_s = make_store(cache, args.hours)
    store = Store.open(root)
    log = store.logs_table().to_pylist()[0]
    samples = int(log["sample_count"]) * CHANNELS
    messages: dict[str, list[int]] = {}
    app = LabelApp(
        LabelSession(store, SegmentQueue.open(store, kind="window")),
        LogViews(store),
        port=free_port(),
        author="bench",
    )
    warm: list[float] = []
    cold: list[float] = []
    warm_answer: list[float] = []  # keydown to the server's answer arriving in the page
    cold_answer: list[float] = []
    looking: list[float] = []  # warm, the labeller looks LOOK_MS at each segment first
    looking_answer: list[float] = []
    ack_lag: list[float] = []  # page ready -> the server has its acknowledgement (warm)
    try:
        with browser() as chromium:
            page = open_ui(chromium, app.url)
            (view,) = wait_for_clients(app, 1)
            count_messages(view, messages)
            app.prewarmed.join()  # the path and whole-log strip, computed at start
            for channel, box in view._channel_boxes.items():  # all ten plotted
                box.value = True
                view.shown_channels[channel] = True
            view.step(1)
            wait_ready(page)
            PHASE[0] = "warm"
            for _ in range(args.presses):
                wait_ready(page)
                ack_lag.append(server_heard_ack(view))
                total, answered = press(page)
                warm.append(total)
                warm_answer.append(answered)
            PHASE[0] = "looking"
            for _ in range(args.looking):
                wait_ready(page)
                page.wait_for_timeout(LOOK_MS)  # the 3D view follows (SCENE_PAUSE_S)
                server_heard_ack(view)
                total, answered = press(page)
                looking.append(total)
                looking_answer.append(answered)
            wait_ready(page)
            PHASE[0] = "cold"
            for _ in range(args.cold):
                wait_ready(page)
                app.views.drop_caches()
                server_heard_ack(view)
                total, answered = press(page)
                cold.append(total)
                cold_answer.append(answered)
            plots = len(view._plots)
    finally:
        app.stop()

    def p95(values: list[float]) -> float:
        return sorted(values)[int(0.95 * (len(values) - 1))]

    load = os.getloadavg()
    rows = [
        ("warm: next segment drawn", len(warm), statistics.median(warm), p95(warm), "< 200 ms"),
        ("cold: first segment of a log", len(cold), statistics.median(cold), p95(cold), "< 200 ms"),
        (
            f"warm, {LOOK_MS} ms looked at each",
            len(looking),
            statistics.median(looking),
            p95(looking),
            "< 200 ms",
        ),
        (
            "  warm: server's answer in the page",
            len(warm),
            statistics.median(warm_answer),
            p95(warm_answer),
            "",
        ),
        (
            "  cold: server's answer in the page",
            len(cold),
            statistics.median(cold_answer),
            p95(cold_answer),
            "",
        ),
    ]
    print_table(
        f"Labelling UI in chromium: {args.hours:g} h log, {CHANNELS} signals at {RATE_HZ} Hz "
        f"({samples:,} samples), {plots} plots; load average " + " ".join(f"{x:.2f}" for x in load),
        ["keypress to plots drawn", "presses", "median ms", "p95 ms", "goal"],
        rows,
    )
    print(
        f"warm: the server had the page's acknowledgement {statistics.median(ack_lag):.1f} ms "
        f"(median; p95 {p95(ack_lag):.1f} ms) after the page was ready"
    )
    per_switch = {
        phase: sorted(
            (
                (k.split(":", 1)[1], n / presses, size / presses / 1e3)
                for k, (n, size) in messages.items()
                if k.startswith(phase + ":")
            ),
            key=lambda row: -row[2],
        )
        for phase, presses in (("warm", len(warm)), ("looking", len(looking)), ("cold", len(cold)))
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
        "(CSV written, ingested with 2.56 s windows)"
    )
    write_json(
        "label_ui",
        {
            "machine": machine(),
            "hours": args.hours,
            "samples": samples,
            "plots": plots,
            "store_made_s": made_s,
            "warm_ms": warm,
            "cold_ms": cold,
            "warm_median_ms": statistics.median(warm),
            "warm_p95_ms": p95(warm),
            "cold_median_ms": statistics.median(cold),
            "cold_p95_ms": p95(cold),
            "warm_answer_ms": warm_answer,
            "cold_answer_ms": cold_answer,
            "looking_ms": looking,
            "looking_median_ms": statistics.median(looking) if looking else None,
            "looking_p95_ms": p95(looking) if looking else None,
            "looking_answer_ms": looking_answer,
            "load_average": load,
            "ack_lag_ms": ack_lag,
            "messages_per_switch": per_switch,
        },
    )


if __name__ == "__main__":
    main()
