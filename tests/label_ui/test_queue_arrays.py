"""The queue's orders and filters sorted as arrays give what its key functions give, row by
row: on a hexapod store with patches, windows and two detectors' contacts (twins), with
labels, clearings and disagreements set."""

from __future__ import annotations

import pytest

from terrainlog.cli import main as cli
from terrainlog.label_ui import queue as q
from terrainlog.simulate import simulate
from terrainlog.store import Store


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    out = tmp_path_factory.mktemp("queue-arrays")
    log = simulate(out, robot="hexapod", duration_s=30.0, seed=5, source_labels=True)
    root = out / "store"
    assert cli(["ingest", str(log.bag), "--profile", log.profile, "--store", str(root)]) == 0
    return Store.open(root)


def by_keys(queue: q.SegmentQueue, where: q.QueueFilter) -> list[str]:
    chosen = [r for r in queue.rows if queue._passes(r, where)]
    key = q._ORDER_KEYS[where.order]
    return [r.segment_id for r in sorted(chosen, key=lambda r: key(queue, r))]


@pytest.mark.parametrize("kind", [None, "contact"])
def test_every_order_and_filter_as_arrays_equals_the_key_order(store: Store, kind: str) -> None:
    queue = q.SegmentQueue.open(store, kind=kind)
    ids = [r.segment_id for r in queue.rows]
    for i in ids[::7]:
        queue.labels[i] = "gravel"
    queue.cleared.update(ids[3::29])
    queue.conflicts.update({i: [("a", "sand"), ("b", "grass")] for i in ids[5::31]})
    assert queue.twins or kind is None  # two detectors found some stances
    compared = 0
    for order in q.ORDERS:
        for state in q.STATES:
            for log in ("all", *queue.log_names()):
                for detector in ("all", *queue.detectors()):
                    where = q.QueueFilter(order=order, state=state, log=log, detector=detector)
                    assert queue.ordered(where) == by_keys(queue, where), where
                    compared += bool(by_keys(queue, where))
    assert compared > 20
