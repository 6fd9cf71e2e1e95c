"""Claims shared by labelling servers, and what the queue knows of people's reviews, on a
real store (no browser)."""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import pytest
from conftest import simulated_store

from terrainlog.label_ui import LabelSession, QueueFilter, SegmentQueue
from terrainlog.label_ui.claims import ClaimBook, claims_folder
from terrainlog.label_ui.queue import detector_of
from terrainlog.store import Store


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_store(tmp_path_factory.mktemp("ui-claims"), seed=3)


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Store:
    shutil.copytree(base_store, tmp_path / "store")
    return Store.open(tmp_path / "store")


def test_a_claim_keeps_other_servers_away_until_released_or_lapsed(store: Store) -> None:
    one, two = ClaimBook(store.root), ClaimBook(store.root, lease_s=0.3)  # two servers
    assert one.take("s1", "one/1", "ann") is not None
    assert two.take("s1", "two/7", "bob") is None  # held by the first server's page
    assert two.holder_of("s1") is not None and two.holder_of("s1").author == "ann"  # type: ignore[union-attr]
    assert set(two.others("two/7")) == {"s1"} and not one.others("one/1")
    two.release("s1", "two/7")  # not its claim: stays
    assert two.take("s1", "two/7", "bob") is None
    # lingers, so other servers see its label first (2 s: a loaded machine can stall for a
    # few tenths between the release and the take, which a 0.2 s settle could lose)
    one.release("s1", "one/1", settle_s=2.0)
    assert two.take("s1", "two/7", "bob") is None
    time.sleep(2.1)
    assert two.take("s1", "two/7", "bob") is not None
    time.sleep(0.4)  # the second server died: its lease lapses by itself
    assert one.take("s1", "one/1", "ann") is not None
    assert (claims_folder(store.root) / "s1.json").is_file()
    assert Store.open(store.root).segments_table().num_rows > 0  # the store opens as before


def test_of_many_pages_racing_for_one_segment_one_wins(store: Store) -> None:
    books = [ClaimBook(store.root) for _ in range(8)]
    won: list[str] = []
    start = threading.Barrier(len(books))

    def race(i: int) -> None:
        start.wait()
        if books[i].take("s2", f"server{i}/1", f"author{i}") is not None:
            won.append(f"server{i}/1")

    threads = [threading.Thread(target=race, args=(i,)) for i in range(len(books))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(won) == 1
    assert books[0].holder_of("s2").holder == won[0]  # type: ignore[union-attr]


def test_people_who_disagree_are_kept_and_ordered_first(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="patch")
    session = LabelSession(store, queue)
    a, b, c = queue.ordered(QueueFilter(order="by log"))[3:6]
    session.label([a], "asphalt", "ann")
    session.label([a], "ice", "bob")
    session.label([b], "mud", "ann")
    session.label([b], "mud", "bob")  # agreeing is no conflict
    session.label([c], "ice", "ann")
    session.label([c], "snow", "ann")  # one person changing their mind is no conflict
    fresh = SegmentQueue.open(store, kind="patch")
    assert fresh.conflicts == {a: [("ann", "asphalt"), ("bob", "ice")]}
    assert fresh.ordered(QueueFilter(order="disagreements"))[0] == a
    assert fresh.reviewed() == 3  # three segments now carry a person's label


def test_a_rejected_contact_counts_as_reviewed_and_leaves_the_work(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="contact")
    session = LabelSession(store, queue)
    work = queue.ordered(QueueFilter(state="unlabelled"))
    first = work[0]
    session.label([first], "gravel", "ann")
    session.reject(first, "ann")
    fresh = SegmentQueue.open(store, kind="contact")
    assert first in fresh.cleared
    assert first not in fresh.ordered(QueueFilter(state="unlabelled"))
    left = fresh.ordered(QueueFilter(state="unlabelled"))
    assert fresh.ordered(QueueFilter()).index(first) >= len(left)  # after the work left
    assert fresh.reviewed() == 1


def test_each_contact_names_its_detector(store: Store) -> None:
    queue = SegmentQueue.open(store, kind="contact")
    detectors = queue.detectors()
    assert detectors == ["leg_accel/x", "wrench/force.z"]
    only = queue.ordered(QueueFilter(detector="wrench/force.z"))
    assert only and all(queue.row(s).detector == "wrench/force.z" for s in only)
    assert detector_of("patch", '{"kind": "patch"}') == "patch"
    assert detector_of("window", "not json") == "window"


def test_plots_keep_units_apart_and_put_the_defining_signal_first(store: Store) -> None:
    from terrainlog.label_ui import LogViews
    from terrainlog.label_ui.app import PALETTE
    from terrainlog.label_ui.signals import SIGNAL_PALETTE, plot_groups

    queue = SegmentQueue.open(store, kind="contact")
    row = queue.row(queue.ordered(QueueFilter(detector="wrench/force.z"))[0])
    views = LogViews(store)
    log = views.log(row.log_id)
    channels = {n: (list(i.fields), list(i.units)) for n, i in log.channels.items()}
    groups = plot_groups(channels, ["imu", "leg_accel"], member=row.member, detector=row.detector)
    views.close()
    first = groups[0]
    assert first.defining and first.fields == (f"{row.member}.force.z",) and first.unit == "N"
    for group in groups:  # one unit per plot, the unit in its title
        units = {
            channels[group.channel][1][channels[group.channel][0].index(f)] for f in group.fields
        }
        assert units == {group.unit} and group.key.endswith(f"· {group.unit}")
    imu_units = [g.unit for g in groups if g.channel == "imu"]
    assert len(imu_units) == len(set(imu_units)) >= 2  # acceleration apart from rates
    legs = [g for g in groups if g.channel == "leg_accel"]
    assert legs and all(f.startswith(f"{row.member}.") for g in legs for f in g.fields)
    assert legs[0].labels == ("x", "y", "z")  # the next leg's contact reuses the plot
    terrain = {"#{:02x}{:02x}{:02x}".format(*rgb) for rgb in PALETTE}
    assert not terrain & {c.lower() for c in SIGNAL_PALETTE}


@pytest.mark.parametrize("where", ["folder", "s3"])
def test_a_claim_released_after_a_label_keeps_other_servers_away_until_they_read_it(
    where: str, request: pytest.FixtureRequest
) -> None:
    """A page of server one labels s1 (label time t) and moves on. Server two's queue has not
    read that label yet (its poll of the labels table is slow: 10 s on S3 under load), so
    the settle time alone would let it send bob to s1 once it passes. The lingering claim
    keeps server two away until its queue holds a label of s1 at t or later."""
    if where == "s3":
        root: object = f"s3://{request.getfixturevalue('s3_bucket')}/store"
    else:
        root = request.getfixturevalue("store").root
    one, two = ClaimBook(root), ClaimBook(root)  # type: ignore[arg-type]
    t = time.time()
    assert one.take("s1", "one/1", "ann") is not None
    one.release("s1", "one/1", settle_s=0.2, labelled_at=t)
    time.sleep(0.4)  # past the settle time
    assert two.take("s1", "two/1", "bob") is None  # not read there yet: kept away
    assert two.take("s1", "two/1", "bob", label_time=t - 5) is None  # an older label
    lingering = two.holder_of("s1")
    assert lingering is not None and lingering.labelled_at == pytest.approx(t)
    assert lingering.seen_by(t) and not lingering.seen_by(None)
    assert two.take("s1", "two/1", "bob", label_time=t) is not None  # read: may go there
    # without a label the claim lapses after the settle time, as before
    assert one.take("s2", "one/1", "ann") is not None
    one.release("s2", "one/1", settle_s=0.2)
    time.sleep(0.4)
    assert two.take("s2", "two/1", "bob") is not None
