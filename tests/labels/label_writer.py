"""A label-writer process for the concurrency and kill tests.

    python label_writer.py STORE NAME COUNT [DELTA_RETRIES ATTEMPTS]

Prints `ready`, waits for a line on stdin, then appends COUNT events (one commit each) and
prints `committed EVENT_ID ATTEMPTS` after each commit lands. With DELTA_RETRIES 0, every
lost commit race reaches terrainlog's own retry loop instead of delta-rs's.
"""

from __future__ import annotations

import sys

from terrainlog.labels import events
from terrainlog.store import Store
from terrainlog.store.files import store_location

LABELS = ["asphalt", "ice", "snow", "gravel", "sand", "mud", "grass", "flooring"]


def main(argv: list[str]) -> int:
    root, name, count = store_location(argv[0]), argv[1], int(argv[2])
    if len(argv) > 3:
        events.DELTA_RETRIES = int(argv[3])
        events.MAX_ATTEMPTS = int(argv[4])
    store = Store.open(root)
    segments = sorted(events.known_segment_ids(store))
    offset = sum(map(ord, name))
    print("ready", flush=True)
    sys.stdin.readline()
    for i in range(count):
        event = events.LabelEvent(
            segment_id=segments[(offset + i) % len(segments)],
            label=LABELS[i % len(LABELS)],
            author=name,
            note=f"{name} #{i}",
        )
        done = events.append_events(store, [event], description=f"{name} #{i}")
        print(f"committed {done.event_ids[0]} {done.attempts}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
