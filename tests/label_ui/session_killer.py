"""A process that runs the labelling session's actions on a store, for the kill tests.

    python session_killer.py correct STORE SEGMENT START END STEP
        one correction of SEGMENT to [START, END), SIGKILLed at STEP of its store writes:
        1 before the journal is written, 2 before the segments table's commit, 3 after it,
        4 before the labels table's commit, 5 after it (before the journal goes), 6 after
        the action returned and was reported; 0: no kill. The steps hook the Delta writes
        themselves, wherever they are made, so they mean the same for any way of writing.
    python session_killer.py loop STORE SEED
        label, accept, reject, undo and correct contact segments at random (seeded) until
        killed

Each action the session returned (confirmed) is printed as one JSON line, flushed, before
the next begins: {"kind", "event_ids", "segment_ids", "labels", "new", "old"}. "ready" is
printed once the session is open.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
from pathlib import Path
from typing import Any

from terrainlog.label_ui import LabelSession, SegmentQueue
from terrainlog.label_ui.session import Action, SessionError
from terrainlog.labels import events
from terrainlog.store import Store, journal, tables

TERRAINS = ("asphalt", "gravel", "grass", "sand")


def die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def arm(step: int) -> None:
    """SIGKILL this process at `step` of a correction's writes (see the docstring)."""
    write_synced = journal.write_synced

    def writing(path: Path, data: dict[str, Any]) -> None:
        if step == 1 and path.parent.name == "journal":
            die()
        write_synced(path, data)

    journal.write_synced = writing
    for module in (tables, events):  # events writes through tables now; older, itself
        if hasattr(module, "write_deltalake"):
            module.write_deltalake = committing(module.write_deltalake, step)  # type: ignore[attr-defined]


def committing(write: Any, step: int) -> Any:
    def commit(target: Any, *args: Any, **kwargs: Any) -> Any:
        table = Path(str(getattr(target, "table_uri", target))).name
        if (step, table) in ((2, "segments"), (4, "labels")):
            die()
        done = write(target, *args, **kwargs)
        if (step, table) in ((3, "segments"), (5, "labels")):
            die()
        return done

    return commit


def report(action: Action, old: str | None = None, new: str | None = None) -> None:
    line = {
        "kind": action.kind,
        "event_ids": list(action.event_ids),
        "segment_ids": list(action.segment_ids),
        "labels": list(action.labels),
        "old": old,
        "new": new,
    }
    print(json.dumps(line), flush=True)


def open_session(root: Path) -> LabelSession:
    store = Store.open(root)
    session = LabelSession(store, SegmentQueue.open(store, kind="contact"))
    print("ready", flush=True)
    return session


def correct_once(root: Path, segment: str, start: int, end: int, step: int) -> None:
    session = open_session(root)
    arm(step)
    action, new = session.correct(segment, start, end, "killer")
    report(action, segment, new.segment_id)
    if step == 6:
        die()


def loop(root: Path, seed: int) -> None:
    session = open_session(root)
    rng = random.Random(seed)
    history: list[Action] = []
    while True:
        try:
            act(session, rng, history)
        except SessionError:
            continue  # a refused action (e.g. bounds that did not move) writes nothing


def act(session: LabelSession, rng: random.Random, history: list[Action]) -> None:
    queue = session.queue
    segment = rng.choice(queue.rows).segment_id
    kind = rng.choice(["label", "label", "accept", "reject", "undo", "correct", "correct"])
    if kind == "undo" and history:
        last = history.pop()
        report(session.undo(last, "killer"))
    elif kind == "accept" and segment in queue.labels:
        report(session.accept(segment, "killer"))
    elif kind == "reject":
        report(session.reject(segment, "killer"))
    elif kind == "correct":
        row = queue.row(segment)
        start = max(0, row.start_index + rng.randint(-5, 5))
        end = row.end_index + rng.randint(-5, 5)
        action, new = session.correct(segment, start, end, "killer")
        history.append(action)
        report(action, segment, new.segment_id)
    else:
        run = queue.following(segment, rng.randint(1, 3))
        action = session.label(run, rng.choice(TERRAINS), "killer")
        history.append(action)
        report(action)


if __name__ == "__main__":
    what, where = sys.argv[1], Path(sys.argv[2])
    if what == "correct":
        correct_once(where, sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]))
    else:
        loop(where, int(sys.argv[3]))
