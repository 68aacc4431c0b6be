"""The dashboard's connection rules (mirror_imitation.apps.live.listener, .guard) over loopback: idle and
half-sent connections are closed after the head timeout so they cannot hold every slot, a late command body
is answered 408, the page may not be framed, and a host that cannot be bound names --host."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest

from mirror_imitation.apps.live import guard, listener, server
from mirror_imitation.apps.live.listener import bind
from mirror_imitation.experiment.config import ExperimentConfig

pytest.importorskip("starlette", reason="the live extra is missing: pip install -e '.[live]'")
pytest.importorskip("uvicorn", reason="the live extra is missing: pip install -e '.[live]'")


def _fake_dashboard() -> Any:
    """A dashboard's state without a session running: the real config of the paper preset, no agents."""
    config = ExperimentConfig.from_preset("paper")
    session = SimpleNamespace(pipe=SimpleNamespace(config=config), memory=SimpleNamespace(value_dim=2))
    return SimpleNamespace(token="t", showcase=[], session=session, closing=False, message=lambda cursor: {"n": 1})


@pytest.fixture
def served(monkeypatch: pytest.MonkeyPatch) -> Iterator[server.DashboardServer]:
    monkeypatch.setattr(listener, "HEADER_TIMEOUT_S", 0.6)
    monkeypatch.setattr(listener, "MAX_CONNECTIONS", 8)
    monkeypatch.setattr(guard, "BODY_TIMEOUT_S", 0.6)
    running = server.DashboardServer(bind("127.0.0.1", 0))
    running.start(_fake_dashboard())
    yield running
    running.stop()


def _request(port: int, raw: bytes) -> tuple[str, bytes]:
    """The status line and the whole answer to ``raw`` (the server closes: ``Connection: close``)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as conn:
        conn.sendall(raw)
        answer = b""
        while chunk := conn.recv(65536):
            answer += chunk
    return answer.split(b"\r\n", 1)[0].decode(), answer


GET_STATE = b"GET /state HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"


def test_idle_and_half_sent_connections_are_closed_so_they_cannot_hold_every_slot(
    served: server.DashboardServer,
) -> None:
    port = served.sock.getsockname()[1]
    stuck = []
    try:
        for i in range(listener.MAX_CONNECTIONS):  # every slot: half idle, half a request head never finished
            conn = socket.create_connection(("127.0.0.1", port), timeout=5)
            if i % 2:
                conn.sendall(b"GET /state HTTP/1.1\r\nHost: 127")
            stuck.append(conn)
        time.sleep(0.2)
        status, _ = _request(port, GET_STATE)
        assert " 503 " in status, status  # while held, every slot is taken
        deadline = time.monotonic() + 5.0
        for conn in stuck:  # the server closes each one by itself (the client keeps them open)
            conn.settimeout(max(0.1, deadline - time.monotonic()))
            assert conn.recv(4096) == b""
        status, _ = _request(port, GET_STATE)
        assert status.endswith("200 OK"), status
    finally:
        for conn in stuck:
            conn.close()


def test_a_command_whose_body_never_arrives_is_answered_408(served: server.DashboardServer) -> None:
    port = served.sock.getsockname()[1]
    head = b"POST /command HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Dashboard-Token: t\r\nContent-Length: 20\r\n\r\n"
    status, answer = _request(port, head + b'{"cmd"')
    assert " 408 " in status and b"within" in answer, answer


def test_the_page_may_not_be_framed_by_another_site(served: server.DashboardServer) -> None:
    status, answer = _request(served.sock.getsockname()[1], GET_STATE.replace(b"/state", b"/"))
    head = answer.split(b"\r\n\r\n", 1)[0].lower()
    assert status.endswith("200 OK") and b"x-frame-options: deny" in head
    assert b"content-security-policy: frame-ancestors 'none'" in head


@pytest.mark.parametrize(
    ("host", "says"),
    [
        ("evil.invalid", "'evil.invalid' cannot be resolved: choose another --host"),
        ("192.0.2.1", "choose another --host"),
    ],
)
def test_a_host_that_cannot_be_bound_names_the_host_not_the_port(host: str, says: str) -> None:
    with pytest.raises(ValueError, match=f"cannot serve the dashboard on {host}:0 .*{says}") as err:
        bind(host, 0)
    assert "--port" not in str(err.value)
