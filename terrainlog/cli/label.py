"""`terrainlog label`: serve the labelling UI for a store until interrupted."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from typing import TYPE_CHECKING

from terrainlog.cli.common import Subcommands, add_command
from terrainlog.errors import TerrainlogError

if TYPE_CHECKING:
    from terrainlog.label_ui.app import LabelApp

__all__ = ["register"]


def register(commands: Subcommands) -> None:
    parser = add_command(commands, _serve, name="label", store=True)
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--segments", metavar="KIND", help="segments of one kind (patch, window, contact, …)"
    )
    which.add_argument("--dataset", metavar="NAME@N", help="the segments of a dataset version")
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)"
    )
    parser.add_argument(
        "--port",
        type=int,
        default=8080,
        help="port to serve on (default 8080); one in use is an error; 0: a free one, printed",
    )
    parser.add_argument(
        "--author",
        default=os.environ.get("TERRAINLOG_AUTHOR", ""),
        help="the name filled in for each browser (each can change it)",
    )
    parser.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME[:PORT]",
        help="another host name browsers may use for this server, as in the Host and Origin "
        "they send (e.g. a proxy's name); repeatable. Without :PORT the name is accepted on "
        "its default port and on --port",
    )
    parser.add_argument(
        "--token",
        default=os.environ.get("TERRAINLOG_LABEL_TOKEN") or None,
        metavar="TOKEN",
        help="the token browsers must send (default: a new random one each start); a fixed "
        "token lets open pages reconnect after a restart. Also $TERRAINLOG_LABEL_TOKEN",
    )
    parser.add_argument(
        "--fixed-taxonomy",
        action="store_true",
        help="labellers pick only terrains the store's taxonomy has (by default a terrain "
        "typed into New terrain joins it, unclassified)",
    )
    parser.add_argument(
        "--no-token",
        action="store_true",
        help="serve without the token (for a trusted setup, such as behind an authenticating "
        "proxy); Host and Origin are still checked",
    )


def _serve(args: argparse.Namespace) -> int:
    """label segments in the browser

    Serve the labelling UI (viser) on HOST:PORT: a queue of segments with filters and
    progress, plots of each segment with context and of the whole log, the robot's path with
    a marker per segment, hotkeys for the taxonomy's terrains. Every label is appended to the
    store before the page says saved. The page and its WebSocket answer only requests that
    name this server (Host, Origin) and carry the token in the URL printed at start
    (docs/label-ui-security.md).
    """
    from terrainlog.label_ui.app import LabelApp, stop_then_exit
    from terrainlog.label_ui.queue import SegmentQueue
    from terrainlog.label_ui.session import LabelSession
    from terrainlog.label_ui.views import LogViews
    from terrainlog.store import Store

    if args.token is not None and len(args.token) < 16:
        raise TerrainlogError("--token: use at least 16 characters (or leave it out)")
    if not Store.exists(args.store):
        raise TerrainlogError(f"{args.store}: no terrainlog store here")
    store = Store.open(args.store)
    segment_ids = None
    if args.dataset:
        from terrainlog.datasets import load_index

        _info, index = load_index(store, args.dataset)
        segment_ids = set(index.frame["segment_id"].astype(str))
    queue = SegmentQueue.open(store, kind=args.segments, segment_ids=segment_ids)
    app = LabelApp(
        LabelSession(store, queue, fixed_taxonomy=args.fixed_taxonomy),
        LogViews(store),
        host=args.host,
        port=args.port,
        author=args.author,
        token=False if args.no_token else (args.token or True),
        allow_hosts=args.allow_host,
    )
    _say_who_may_connect(app, args)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    labelled, total, _ = queue.progress()
    print(f"terrainlog label: {total} segments ({labelled} labelled) at {app.url}", flush=True)
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        stop_then_exit(app)  # ended within 2 s of SIGTERM, whatever its threads do
    return 0


def _say_who_may_connect(app: LabelApp, args: argparse.Namespace) -> None:
    loopback = args.host in ("127.0.0.1", "localhost", "::1")
    if args.no_token and not loopback:
        print(
            f"terrainlog: warning: serving on {args.host} without a token: anyone who can "
            "reach this machine can label this store",
            file=sys.stderr,
        )
    if args.allow_host or not loopback:
        print(
            "terrainlog: note: browsers must address this server as "
            + ", ".join(app.guard.names()),
            file=sys.stderr,
        )
