"""The dashboard server caps its event streams: one more than the cap is a 503, and a closed stream frees its slot."""

import socket
import time
from types import SimpleNamespace
from typing import Any

import pytest

pytest.importorskip("uvicorn", reason="the live extra is missing: pip install -e '.[live]'")

from mirror_imitation.apps.live import server  # noqa: E402


def _fake_dashboard() -> Any:
    config = SimpleNamespace(phase1=SimpleNamespace(mirror=True))
    session = SimpleNamespace(pipe=SimpleNamespace(config=config), memory=SimpleNamespace(value_dim=2))
    return SimpleNamespace(token="t", showcase=[], session=session, closing=False, message=lambda cursor: {"n": 1})


def _open_stream(port: int) -> tuple[socket.socket, str]:
    conn = socket.create_connection(("127.0.0.1", port), timeout=10)
    conn.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    head = b""
    while b"\r\n" not in head:
        head += conn.recv(4096)
    return conn, head.split(b"\r\n", 1)[0].decode()


def test_event_streams_beyond_the_cap_get_503_and_a_closed_one_frees_its_slot(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(server, "MAX_STREAMS", 3)
    served = server.DashboardServer(server.bind("127.0.0.1", 0))
    served.start(_fake_dashboard())
    port = served.sock.getsockname()[1]
    opened = []
    try:
        for _ in range(3):
            conn, status = _open_stream(port)
            opened.append(conn)
            assert status.endswith("200 OK"), status
        extra, status = _open_stream(port)
        assert " 503 " in status
        extra.close()
        opened.pop().close()
        deadline = time.monotonic() + 10.0
        while True:  # the server sees the closed stream at its next tick
            conn, status = _open_stream(port)
            if status.endswith("200 OK") or time.monotonic() > deadline:
                break
            conn.close()
            time.sleep(0.2)
        opened.append(conn)
        assert status.endswith("200 OK"), status
    finally:
        for conn in opened:
            conn.close()
        served.stop()
