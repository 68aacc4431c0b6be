"""The dashboard's socket and the rules of its HTTP connections: a stuck client cannot shut the others out.

:func:`bind` opens the listening socket before the run starts, with one
error line for an unknown host, an address that is not this machine's and a
busy port. :func:`server_config` is uvicorn's configuration: at most
:data:`MAX_CONNECTIONS` connections (uvicorn answers 503 beyond), a request
head of at most :data:`MAX_HEAD_BYTES`, an idle keep-alive connection closed
after :data:`KEEP_ALIVE_S`, and :class:`TimedH11Protocol`.

uvicorn counts every open connection against its limit, and closes an idle
one only after a response: a connection that never completes its request
head (opened and left idle, or sent a byte at a time) would be kept for as
long as the client likes, so 64 of them made every request answer 503.
:class:`TimedH11Protocol` closes a connection whose request head is not
complete :data:`HEADER_TIMEOUT_S` after it connected or after its last
response; a request being answered (an event stream) is never cut.
"""

from __future__ import annotations

import asyncio
import errno
import socket
from typing import Any

MAX_CONNECTIONS = 64
"""At most this many connections and requests at once (uvicorn answers 503 beyond)."""
HEADER_TIMEOUT_S = 10.0
"""Seconds a connection may take to send a whole request head (after connecting or after its last response)."""
KEEP_ALIVE_S = 5
"""Seconds an idle keep-alive connection is kept after a response."""
MAX_HEAD_BYTES = 16 * 1024
"""The largest request head (request line and headers) read; a longer one is answered 400."""


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port``; one error line naming the option to change if it cannot be.

    Raises:
        ValueError: ``host`` cannot be resolved, is not this machine's, or ``port`` is out of range or busy.
    """
    if not 0 <= port <= 65535:
        raise ValueError(f"--port must be in 0..65535, got {port}")
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind((host, port))
        sock.listen(64)
    except OSError as err:
        sock.close()
        reason = err.strerror or str(err)
        if isinstance(err, socket.gaierror):
            fix = f"the host {host!r} cannot be resolved: choose another --host (127.0.0.1: this machine only)"
        elif err.errno == errno.EADDRNOTAVAIL:
            fix = f"{host} is not an address of this machine: choose another --host"
        elif err.errno == errno.EACCES:
            fix = "a port below 1024 needs privileges: choose another --port (0 picks a free one)"
        else:
            fix = "the port is busy: choose another --port (0 picks a free one)"
        raise ValueError(f"cannot serve the dashboard on {host}:{port} ({reason}); {fix}") from None
    return sock


def _h11_protocol() -> type[asyncio.Protocol]:
    """:class:`TimedH11Protocol`, built on first use (uvicorn is an optional extra)."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class TimedH11Protocol(H11Protocol):
        """uvicorn's h11 protocol that closes a connection whose request head is late (see the module)."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._head_timer: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
            self._head_timer = self.loop.call_later(HEADER_TIMEOUT_S, self._head_late)

        def _head_late(self) -> None:
            self._head_timer = None
            answering = self.cycle is not None and not self.cycle.response_complete
            if not answering and not self.transport.is_closing():
                self.transport.close()

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None
            super().connection_lost(exc)

    return TimedH11Protocol


def server_config(app: Any) -> Any:
    """uvicorn's configuration for the dashboard ``app``: the limits and timeouts of the module docstring."""
    import uvicorn

    return uvicorn.Config(
        app,
        http=_h11_protocol(),
        log_level="warning",
        timeout_graceful_shutdown=2,
        lifespan="off",
        access_log=False,
        limit_concurrency=MAX_CONNECTIONS,
        timeout_keep_alive=KEEP_ALIVE_S,
        h11_max_incomplete_event_size=MAX_HEAD_BYTES,
    )
