"""The labelling UI's screenshots in docs/img, at 1600x1000, in Debian's chromium.

    python web/screenshots.py [--out docs/img]

- `label-ui-patch.png`: a distance patch of the bundled BorealTC sample (ingested into a
  temporary store) that a model has a suggestion for (the coloured band, the pale markers),
  with a queue search typed in (the controls scrolled back to their top, so the Labeller
  panel's progress shows);
- `label-ui-contact.png`: a simulated hexapod's contact, its defining force first, the
  boundaries and their nudge keys.

The model's suggestions are label events of a made-up run (`model:screenshot`), so the
pictures show what a labeller sees after `terrainlog predict`; nothing is trained here.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.compute as pc
from harness import LabelServer, blur, browser, input_in_row, open_ui, wait_ready

from terrainlog.labels.events import LabelEvent, commit_events
from terrainlog.simulate import simulate
from terrainlog.store import Store

REPO = Path(__file__).resolve().parent.parent
TERRAINS = ("asphalt", "grass", "gravel", "snow", "ice")
TOP = """() => {
  const labels = [...document.querySelectorAll('label')];
  const author = labels.find(l => l.textContent.trim() === 'Author');
  for (let a = author; a; a = a.parentElement)
    if (a.scrollHeight > a.clientHeight + 4) a.scrollTop = 0;
}"""


def ingest(*args: str) -> None:
    command = [sys.executable, "-m", "terrainlog", "ingest", *args, "--no-progress"]
    subprocess.run(command, check=True, capture_output=True, cwd=REPO)


def suggest(root: Path, kind: str) -> None:
    """A model's suggestion for every segment of `kind`, confidences spread."""
    store = Store.open(root)
    segments = store.segments_table()
    ids = segments.filter(pc.equal(segments.column("kind"), kind)).column("segment_id")
    events = [
        LabelEvent(
            segment_id,
            TERRAINS[i % len(TERRAINS)],
            "model:screenshot",
            origin="model:screenshot",
            confidence=round(0.35 + 0.6 * ((i * 37) % 100) / 100, 2),
        )
        for i, segment_id in enumerate(ids.to_pylist())
    ]
    commit_events(store, events)


def shoot(server: LabelServer, chromium: object, out: Path, search: str = "") -> None:
    page = open_ui(chromium, f"{server.url}&author=ana", author="ana")
    if search:
        input_in_row(page, "Search queue").fill(search)
        blur(page)
    time.sleep(2.0)  # the whole-log strip and the path arrive after the segment
    wait_ready(page)
    page.evaluate(TOP)  # typing scrolled the controls: the Labeller panel's progress in view
    time.sleep(0.3)
    page.screenshot(path=str(out))
    page.close()
    print(f"wrote {out}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "img")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="terrainlog-shots-"))
    boreal = work / "boreal"
    ingest("data/sample/borealtc", "--profile", "husky-borealtc", "--store", str(boreal))
    suggest(boreal, "patch")
    log = simulate(work / "sim", robot="hexapod", duration_s=20.0, seed=3)
    hexapod = work / "hexapod"
    ingest(str(log.bag), "--profile", log.profile, "--store", str(hexapod))
    with browser() as chromium:
        with LabelServer(boreal, "--segments", "patch") as server:
            shoot(server, chromium, args.out / "label-ui-patch.png", search="snow")
        with LabelServer(hexapod, "--segments", "contact") as server:
            shoot(server, chromium, args.out / "label-ui-contact.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
