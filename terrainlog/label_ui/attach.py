"""Start a viser server with a `Guard` in front of every request, in the same process.

viser 1.1.1 serves its page and its WebSocket from one `websockets.asyncio.server.serve`
call, with a `process_request` hook of its own (the static files) and no way to add
another. `start_guarded` gives viser's server module a view of `websockets` in which
`serve` composes the guard's hooks in front of viser's: the guard sees each request
first and refuses it (403) before viser serves a byte of the page or handles a GUI
message. Only viser's module sees the change; every other user of `websockets` in the
process keeps the real `serve`.

It fails closed: when viser no longer starts its server through that call (an upgrade
changed its internals), the server is stopped and `AccessError` raised, so the UI never
runs unguarded.
"""

from __future__ import annotations

import contextlib
import io
import threading
import types
from collections.abc import Callable
from typing import Any

import viser
import websockets
import websockets.asyncio.server

from terrainlog.errors import TerrainlogError
from terrainlog.label_ui.guard import AccessError, Guard

__all__ = ["start_guarded"]

_START = threading.Lock()  # one guarded start at a time: `_pending` names its guard


class _Pending:
    guard: Guard | None = None
    calls = 0


_pending = _Pending()
_real_serve = websockets.asyncio.server.serve


class _View(types.ModuleType):
    """A module that answers like `real` except for the names given."""

    def __init__(self, real: types.ModuleType, **overrides: Any) -> None:
        super().__init__(real.__name__, real.__doc__)
        self._real = real
        self.__dict__.update(overrides)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


Hook = Callable[..., Any]


def _composed(first: Hook, then: Hook | None) -> Hook:
    def hook(*args: Any) -> Any:
        answer = first(*args)
        if answer is not None or then is None:
            return answer
        return then(*args)

    return hook


def _guarded_serve(*args: Any, **kwargs: Any) -> Any:
    guard = _pending.guard
    if guard is None:  # a viser server started elsewhere, not through start_guarded
        return _real_serve(*args, **kwargs)
    _pending.calls += 1
    kwargs["process_request"] = _composed(guard.process_request, kwargs.get("process_request"))
    kwargs["process_response"] = _composed(guard.process_response, kwargs.get("process_response"))
    return _real_serve(*args, **kwargs)


def _infra_module() -> types.ModuleType:
    from viser.infra import _infra

    return _infra


def _install() -> None:
    infra = _infra_module()
    current = getattr(infra, "websockets", None)
    if isinstance(current, _View):
        return
    if current is not websockets:
        raise AccessError(
            f"viser {viser.__version__}: its server no longer uses websockets as terrainlog "
            "expects; the UI's origin and token guard cannot attach, so it will not start"
        )
    server_view = _View(websockets.asyncio.server, serve=_guarded_serve)
    asyncio_view = _View(websockets.asyncio, server=server_view)
    setattr(infra, "websockets", _View(websockets, asyncio=asyncio_view))  # noqa: B010


def start_guarded(guard: Guard, *, host: str, port: int) -> viser.ViserServer:
    """A started `viser.ViserServer` on host:port whose every request passes `guard`."""
    _install()
    with _START:
        _pending.guard, _pending.calls = guard, 0
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # its banner's URL has no token
                server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            calls, _pending.guard = _pending.calls, None
    if calls == 0:
        server.stop()
        raise AccessError(
            f"viser {viser.__version__} started its server without websockets.serve; the "
            "UI's origin and token guard did not attach, so it will not run"
        )
    if port != 0 and server.get_port() != port:  # viser moves on to the next free port
        taken = server.get_port()
        server.stop()
        raise TerrainlogError(
            f"port {port} on {host} is in use (by another server); choose another --port, "
            f"or --port 0 for a free one (the next free port was {taken})"
        )
    guard.bind(server.get_port())
    return server
