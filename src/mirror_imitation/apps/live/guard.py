"""Who may talk to the dashboard: only this machine's names in the Host header, and commands only from its page.

- :class:`HostGuard` (ASGI middleware) refuses a request whose Host header is
  not one of :func:`allowed_hosts` (DNS rebinding: a page of another site
  whose name was made to resolve to 127.0.0.1 must not read or drive the run).
- :func:`check_command_request` lets a command in only with the page's
  per-session token and, from a browser, the page's own origin;
  :func:`read_body` refuses a body that is too large before reading it all,
  or that is not all sent within :data:`BODY_TIMEOUT_S`.
- :data:`FRAME_HEADERS`: the page may not be framed by another site (the
  page can drive the twin: no clickjacking).
"""

from __future__ import annotations

import asyncio
import hmac
from collections.abc import AsyncIterator, Mapping
from typing import Any

from mirror_imitation.apps.live.commands import MAX_BODY_BYTES, CommandError

LOCAL_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
"""The Host header names accepted by default: this machine only (no DNS rebinding)."""
WILDCARDS = frozenset({"", "0.0.0.0", "::"})


def allowed_hosts(host: str = "127.0.0.1") -> frozenset[str] | None:
    """The Host header names the dashboard answers when it listens on ``host``.

    A wildcard address: any name (None); else :data:`LOCAL_NAMES` and ``host`` (the default adds nothing).
    """
    name = host.strip().strip("[]").lower()
    return None if name in WILDCARDS else LOCAL_NAMES | {name}


def host_name(header: str | None) -> str | None:
    """The name in a Host header (``name``, ``name:port``, ``[v6]:port``), lower case; None if malformed."""
    if not header:
        return None
    text = header.strip().lower()
    if text.startswith("["):
        name, sep, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else rest
        return name if sep and (not port or port.isdigit()) else None
    name, _, port = text.partition(":")
    return name if name and (not port or port.isdigit()) and ":" not in port else None


class HostGuard:
    """ASGI middleware: a request whose Host header is not among ``allowed`` gets 400 and one line."""

    def __init__(self, app: Any, allowed: frozenset[str] | None) -> None:
        self.app, self.allowed = app, allowed

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if self.allowed is not None and scope["type"] == "http":
            header = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
            name = host_name(header)
            if name not in self.allowed:
                from starlette.responses import PlainTextResponse

                text = (
                    f"error: this dashboard answers only for {', '.join(sorted(self.allowed))}, not Host {header!r}; "
                    "open it by one of those names, or start live with --host NAME"
                )
                await PlainTextResponse(text, status_code=400)(scope, receive, send)
                return
        await self.app(scope, receive, send)


FRAME_HEADERS = {"X-Frame-Options": "DENY", "Content-Security-Policy": "frame-ancestors 'none'"}
"""The page's response headers that forbid any other page to frame it (old browsers and new)."""
BODY_TIMEOUT_S = 10.0
"""Seconds a command's body may take to arrive once its headers have."""

TOKEN_HEADER = "x-dashboard-token"
"""The request header that carries the page's per-session token."""


def check_command_request(headers: Mapping[str, str], token: str) -> None:
    """Let a command in only from the dashboard's own page.

    Raises:
        CommandError: 403 without the page's token, or with an ``Origin`` that is not the page's.
    """
    given = headers.get(TOKEN_HEADER, "")
    if not hmac.compare_digest(given.encode("utf-8", "replace"), token.encode()):
        raise CommandError(403, "commands are accepted only from the dashboard's page (the session token is missing)")
    origin = headers.get("origin")
    if origin is not None and origin != f"http://{headers.get('host', '')}":
        raise CommandError(
            403, f"commands are accepted only from the dashboard's page, not from origin {origin[:80]!r}"
        )


async def read_body(length: str | None, chunks: AsyncIterator[bytes], limit: int = MAX_BODY_BYTES) -> bytes:
    """The request body, refused (413) as soon as it is longer than ``limit`` bytes, or (408) if it is late."""
    if length is not None and (not length.isdigit() or int(length) > limit):
        raise CommandError(413, f"a command is at most {limit} bytes")

    async def read() -> bytes:
        body = b""
        async for chunk in chunks:
            body += chunk
            if len(body) > limit:
                raise CommandError(413, f"a command is at most {limit} bytes")
        return body

    try:
        return await asyncio.wait_for(read(), BODY_TIMEOUT_S)
    except TimeoutError:
        raise CommandError(408, f"a command's body must arrive within {BODY_TIMEOUT_S:g} s; send it whole") from None
