"""Two pages of one server label at the same moment: the lock-order cycle of issue 23,
made deterministic without a browser.

Two raw viser clients connect to an in-process `LabelApp` (real websockets, real views,
a real store). Each of two threads holds its own view's lock, as a label callback does,
meets the other at a barrier, and labels. Before the server's `Notifier`, the first to
commit waited for the other view's lock (to redraw it) while holding its own, and the
other did the same: both threads hung for good. Now both labels land, once each, both
views move on, and each view is told of the other's label.
"""

from __future__ import annotations

import shutil
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from access_support import RawClient, human_events, make_store, serve_app
from ui_support import wait_for

from terrainlog.label_ui.app import RENEW_S, ClientView, LabelApp, wait_for_clients
from terrainlog.label_ui.claims import ClaimBook
from terrainlog.label_ui.watch import ACTIVITY


@pytest.fixture(scope="module")
def base_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_store(tmp_path_factory.mktemp("notify"))


@pytest.fixture
def store(base_store: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "store"
    shutil.copytree(base_store, copy)
    return copy


def drain(client: RawClient, stop: threading.Event) -> None:
    """Read what the server sends (a real page would), so its socket never backs up."""
    while not stop.is_set():
        try:
            client.connection.recv(timeout=0.2)
        except TimeoutError:
            continue
        except Exception:
            return


@pytest.fixture
def two_views(store: Path) -> Iterator[tuple[LabelApp, list[ClientView]]]:
    with serve_app(store) as app:
        url = f"ws://127.0.0.1:{app.server.get_port()}/?token={app.guard.token}"
        clients = [RawClient(url), RawClient(url)]
        stop = threading.Event()
        try:
            for client in clients:
                client.wait_for("Author", "asphalt [1]")
            views = wait_for_clients(app, 2)
            readers = [threading.Thread(target=drain, args=(c, stop), daemon=True) for c in clients]
            for reader in readers:
                reader.start()
            yield app, views
        finally:
            stop.set()
            for client in clients:
                client.close()


def test_two_views_labelling_at_once_each_holding_its_lock_both_finish(
    two_views: tuple[LabelApp, list[ClientView]], store: Path
) -> None:
    _app, (ann, bob) = two_views
    ann.author.value = "ann"  # type: ignore[misc]
    bob.author.value = "bob"  # type: ignore[misc]
    shown = {"ann": ann.current, "bob": bob.current}
    assert shown["ann"] != shown["bob"]  # each holds its own claim
    barrier = threading.Barrier(2, timeout=10)
    errors: list[BaseException] = []

    def label(view: ClientView, terrain: str) -> None:
        try:
            with view.lock:  # what a key's callback holds while it labels
                barrier.wait()
                view.label(terrain)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [
        threading.Thread(target=label, args=(ann, "asphalt"), daemon=True),
        threading.Thread(target=label, args=(bob, "ice"), daemon=True),
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    stuck = [b for b in ACTIVITY.stuck(5.0) if "view" in b.what]
    assert not [t.name for t in threads if t.is_alive()], f"deadlocked: {stuck}"
    assert not errors
    events = human_events(store)
    assert sorted((e["author"], e["segment_id"], e["label"]) for e in events) == sorted(
        [("ann", shown["ann"], "asphalt"), ("bob", shown["bob"], "ice")]
    )
    assert ann.current != shown["ann"] and bob.current != shown["bob"]  # both moved on
    assert ann.labelling_panel.status.content.startswith(
        "Saved"
    ) and bob.labelling_panel.status.content.startswith("Saved")
    # each view hears of the other's label from the notifier's thread
    wait_for(
        lambda: all(
            "reviewed by people: 2 of" in v.queue_panel.progress.content for v in (ann, bob)
        ),
        what="both views count both labels",
    )


def test_a_view_whose_lock_stays_busy_never_holds_up_the_others(
    two_views: tuple[LabelApp, list[ClientView]], store: Path
) -> None:
    """One page stuck (its lock held by a thread that never lets go) still lets the other
    label, move on and hear of labels; the stuck one is told once it lets go."""
    app, (ann, bob) = two_views
    bob.author.value = "bob"  # type: ignore[misc]
    release = threading.Event()
    held = threading.Event()

    def hold(view: ClientView) -> None:
        with view.lock:
            held.set()
            release.wait(30)

    holder = threading.Thread(target=hold, args=(ann,), daemon=True)
    holder.start()
    held.wait(10)
    try:
        for terrain in ("ice", "mud"):
            done = threading.Thread(target=bob.label, args=(terrain,), daemon=True)
            done.start()
            done.join(timeout=30)
            assert not done.is_alive()
        before = app.notifier.delivered  # read first: the notifier may tell bob at once
        app.labels_changed()  # as the poller does after another writer's commit
        wait_for(lambda: app.notifier.delivered > before, what="bob told while ann is stuck")
        assert "reviewed by people: 2 of" in bob.queue_panel.progress.content
        assert "reviewed by people: 2 of" not in ann.queue_panel.progress.content
    finally:
        release.set()
    holder.join(timeout=10)
    wait_for(
        lambda: "reviewed by people: 2 of" in ann.queue_panel.progress.content,
        what="ann told later",
    )
    assert sorted(e["label"] for e in human_events(store)) == ["ice", "mud"]


def test_a_page_whose_claim_another_took_meanwhile_says_so(
    two_views: tuple[LabelApp, list[ClientView]], store: Path
) -> None:
    """A server stalled past the lease (its claims lapsed) finds, at its next renewal, that
    a page of another server took its page's segment: the page says who has it, instead of
    two people labelling one segment unawares."""
    app, (ann, _bob) = two_views
    segment = ann.current
    assert segment is not None and ann.claimed == segment
    app.claims.release(segment, ann.holder, settle_s=0)  # as if its lease had lapsed
    other = ClaimBook(store)
    assert other.take(segment, "another-server/1", "zoe") is not None
    wait_for(
        lambda: ann.segment_panel.held_by == "zoe", timeout_s=RENEW_S * 3, what="the renewal saw it"
    )
    assert "zoe has this segment open on another page" in ann.segment_panel.info.content
    assert ann.claimed is None
    assert other.holder_of(segment).holder == "another-server/1"  # type: ignore[union-attr]
