"""Who may talk to the dashboard: Host names (DNS rebinding), the page's token and origin, body size."""

import asyncio

import pytest

from mirror_imitation.apps.live.guard import LOCAL_NAMES, HostGuard, allowed_hosts, host_name


@pytest.mark.parametrize(
    ("header", "name"),
    [
        ("127.0.0.1:8765", "127.0.0.1"),
        ("LocalHost", "localhost"),
        ("[::1]:8765", "::1"),
        ("evil.example:80", "evil.example"),
        ("", None),
        ("a:b", None),
        ("[::1", None),
    ],
)
def test_host_names_are_read_from_the_header(header, name) -> None:
    assert host_name(header) == name


def test_only_localhost_names_unless_a_host_was_given() -> None:
    assert allowed_hosts() == allowed_hosts("127.0.0.1") == allowed_hosts("localhost") == LOCAL_NAMES
    assert allowed_hosts("robot.lab") == LOCAL_NAMES | {"robot.lab"}
    assert allowed_hosts("0.0.0.0") is None and allowed_hosts("[::]") is None


def _ask(allowed, header: str) -> tuple[int, bytes]:
    async def inner(scope, receive, send):
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    sent: list[dict] = []

    async def send(message):
        sent.append(message)

    async def receive():
        return {"type": "http.request", "body": b""}

    scope = {"type": "http", "method": "GET", "path": "/", "headers": [(b"host", header.encode())]}
    asyncio.run(HostGuard(inner, allowed)(scope, receive, send))
    return sent[0]["status"], b"".join(m.get("body", b"") for m in sent[1:])


def test_a_rebound_host_name_is_refused_with_one_line() -> None:
    assert _ask(allowed_hosts(), "127.0.0.1:8765") == (200, b"ok")
    assert _ask(allowed_hosts(), "localhost:8765") == (200, b"ok")
    status, body = _ask(allowed_hosts(), "attacker.example:8765")
    assert status == 400 and body.startswith(b"error: ") and b"--host" in body and body.count(b"\n") == 0
    assert _ask(allowed_hosts("robot.lab"), "robot.lab:8765")[0] == 200
    assert _ask(allowed_hosts("0.0.0.0"), "attacker.example")[0] == 200
