"""The dashboard's server without a browser (mirror_imitation.apps.live.server): the socket, the messages a
browser is sent, the routes over real HTTP on a free port, and the cap on event streams (one more than the cap
is a 503, a closed stream frees its slot). The page itself is tested in Chromium."""

from __future__ import annotations

import base64
import importlib.util
import io
import json
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from PIL import Image

from mirror_imitation.apps.live import server
from mirror_imitation.apps.live.commands import CommandError
from mirror_imitation.apps.live.listener import bind
from mirror_imitation.apps.live.server import Dashboard, DashboardServer, require_server
from mirror_imitation.apps.live.session import LiveConfig, LiveSession
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import Pipeline, build

pytest.importorskip("starlette", reason="the live extra is missing: pip install -e '.[live]'")
pytest.importorskip("uvicorn", reason="the live extra is missing: pip install -e '.[live]'")


@pytest.fixture(scope="module")
def pipe() -> Pipeline:
    return build(ExperimentConfig.from_preset("paper", encoder="pixels:16", t=20, n_test=2, dataset_n=240))


@pytest.fixture
def session(pipe: Pipeline) -> Iterator[LiveSession]:
    live = LiveSession(pipe, LiveConfig(clock="sim", showcase=False), display=True)
    yield live
    live.close()


def test_bind_listens_on_a_free_port_and_a_busy_one_is_one_clear_error() -> None:
    sock = bind("127.0.0.1", 0)
    try:
        port = sock.getsockname()[1]
        assert port > 0
        with pytest.raises(
            ValueError, match=rf"cannot serve the dashboard on 127.0.0.1:{port} .*choose another --port"
        ):
            bind("127.0.0.1", port)
    finally:
        sock.close()
    with pytest.raises(ValueError, match=r"--port must be in 0..65535, got 70000"):
        bind("127.0.0.1", 70000)


def test_a_missing_server_package_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "uvicorn" else real(name))
    with pytest.raises(ModuleNotFoundError, match=r"needs uvicorn: install the live extra"):
        require_server()


def test_an_image_is_sent_as_a_jpeg_data_url_of_its_size() -> None:
    pixels = np.zeros((20, 30, 3), np.uint8)
    pixels[:, :15] = 255
    url = server._jpeg(pixels)
    assert url.startswith("data:image/jpeg;base64,")
    image = Image.open(io.BytesIO(base64.b64decode(url.partition(",")[2])))
    assert image.size == (30, 20) and image.format == "JPEG"


def test_before_phase_2_the_twin_cannot_be_driven_and_the_message_is_the_start_of_the_story(
    session: LiveSession,
) -> None:
    dashboard = Dashboard(session)
    with pytest.raises(CommandError, match="wait until the memory is full") as err:
        dashboard.command(b'{"cmd": "random"}')
    assert err.value.status == 409
    message = dashboard.message({})
    assert (message["status"], message["clock"], message["phase"]) == ("running", "sim", 1)
    assert (message["pairs"], message["capacity"], message["shown"]) == (0, 20, 0)
    assert message["points"] == [] and message["results"] == [] and message["nmae_running"] is None
    assert not message["drivable"] and message["why"] is None


@pytest.mark.e2e
def test_each_browser_is_sent_only_what_it_does_not_have_yet(session: LiveSession) -> None:
    dashboard = Dashboard(session)
    outcome = session.run()
    assert outcome.status == "done"
    cursor: dict[str, object] = {}
    first = dashboard.message(cursor)
    assert len(first["points"]) == len(outcome.record.kept) and first["pairs"] == len(outcome.memory)
    assert len(first["results"]) == first["shown"] == first["to_show"] > 0
    assert first["nmae_running"] == pytest.approx(np.mean([r["nmae"] for r in first["results"]]), abs=1e-3)
    assert set(first["images"]) == {"mirror", "twin", "imitator"}
    second = dashboard.message(cursor)
    assert second["points"] == [] and second["results"] == [] and second["images"] == {}
    again = dashboard.message({})  # a reload: the whole story from the start
    assert again["points"] == first["points"] and again["results"] == first["results"]
    with pytest.raises(CommandError, match="run is over"):
        dashboard.command(b'{"cmd": "random"}')


def _get(url: str, headers: dict[str, str] | None = None, data: bytes | None = None) -> tuple[int, bytes]:
    request = urllib.request.Request(url, data=data, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as err:
        return err.code, err.read()


def test_the_routes_serve_the_page_and_the_state_and_refuse_a_command_without_the_token(
    session: LiveSession,
) -> None:
    dashboard = Dashboard(session)
    served = DashboardServer(bind("127.0.0.1", 0))
    served.start(dashboard)
    try:
        status, page = _get(served.url)
        assert status == 200 and dashboard.token.encode() in page
        controls = json.loads(_controls_of(page.decode()))
        assert controls["token"] == dashboard.token and len(controls["names"]) == 10
        status, state = _get(served.url + "state")
        assert status == 200 and json.loads(state)["phase"] == 1
        status, body = _get(served.url + "command", data=b'{"cmd": "random"}')
        assert status == 403 and b"token" in body
        status, _ = _get(served.url + "state", {"Host": "evil.example"})
        assert status >= 400
        address = served.sock.getsockname()[:2]
    finally:
        served.stop()
    assert dashboard.closing  # every event stream ends
    with socket.socket() as probe:
        probe.settimeout(5)
        assert probe.connect_ex(address) != 0  # nothing listens any more


def _controls_of(page: str) -> str:
    """The JSON the page was given for its controls (in its ``<script id="controls">``)."""
    start = page.index('<script id="controls" type="application/json">') + len(
        '<script id="controls" type="application/json">'
    )
    return page[start : page.index("</script>", start)]


def _fake_dashboard() -> Any:
    """A dashboard's state without a session running: the real config of the paper preset, no agents."""
    config = ExperimentConfig.from_preset("paper")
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
    served = server.DashboardServer(bind("127.0.0.1", 0))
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
