"""The dashboard: a small ASGI app (Starlette, served by uvicorn) that streams a live run to browsers.

``GET /`` is a static page (no build step); ``GET /events`` is a stream of
server-sent events, one JSON message every :data:`TICK_S` seconds: the
phase, the memory's fill, the latent values of phase 1 (kept red, redundant
green, the paper's Fig. 1 right), the imitation results and running NMAE of
phase 2, each agent's rate and latency, the agents' failures, and the
newest mirror, twin and imitator images (JPEG, only when they changed).
Every connection keeps its own cursor, so a reload or a second tab gets the
whole story from the start. ``GET /state`` is the same message as JSON. The
message also holds both robots' postures, the imitation error over time,
what the user set on the twin and, in phase 2, why the memory answered
what it did (:mod:`.why`: the top stored pairs by attention weight with
thumbnails of their frames).

``POST /command`` takes the page's commands (:mod:`.commands`) for the
``user`` agent (:mod:`.user`), only with the page's per-session token and
origin (:mod:`.guard`); every route answers only this machine's Host names.

:class:`DashboardServer` runs uvicorn in a thread on a socket bound before
the run starts (so a busy port is an error before anything is written), with
the connection limits and timeouts of :mod:`.listener`, and stops it cleanly.
The page may not be framed by another site (``X-Frame-Options`` and CSP
``frame-ancestors``).
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import logging
import secrets
import socket
import threading
import weakref
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np

from mirror_imitation.apps.live.commands import CommandError, parse_command
from mirror_imitation.apps.live.guard import (
    FRAME_HEADERS,
    LOCAL_NAMES,
    HostGuard,
    allowed_hosts,
    check_command_request,
    read_body,
)
from mirror_imitation.apps.live.listener import server_config
from mirror_imitation.apps.live.session import LiveSession
from mirror_imitation.apps.live.topics import (
    ERRORS,
    IMITATOR_FRAME,
    LEARNER,
    MIRROR_FRAME,
    PAIRS,
    PERCEPT,
    PHASE,
    PHASE1_EVENT,
    PHASE2_ERROR,
    PHASE2_RESULT,
    TWIN,
    TWIN_FRAME,
    USER_TWIN,
)
from mirror_imitation.apps.live.why import answered_directly, explain
from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, PAPER_RANGES_DEG, REST_POSTURE
from mirror_imitation.sim import BODIES
from mirror_imitation.sim.backdrop import PHOTOS

log = logging.getLogger(__name__)

TICK_S = 0.25
"""Seconds between two messages to a browser."""

MAX_STREAMS = 16
"""At most this many ``/events`` streams at once (a few tabs); one more is answered 503."""

IMAGES = {"mirror": MIRROR_FRAME, "twin": TWIN_FRAME, "imitator": IMITATOR_FRAME}


def require_server() -> None:
    """An error naming the extra to install if the dashboard's server packages are missing."""
    import importlib.util

    missing = [name for name in ("starlette", "uvicorn") if importlib.util.find_spec(name) is None]
    if missing:
        raise ModuleNotFoundError(
            f"the dashboard needs {' and '.join(missing)}: install the live extra, pip install -e '.[live]'"
        )


@dataclass
class _Story:
    """What happened so far, in order (shared by every browser)."""

    points: list[list[float]] = field(default_factory=list)
    results: list[dict[str, Any]] = field(default_factory=list)
    errors: list[dict[str, str]] = field(default_factory=list)
    error_now: float | None = None
    error_series: list[list[float]] = field(default_factory=list)


def _jpeg(pixels: np.ndarray, quality: int = 80) -> str:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buffer, format="JPEG", quality=quality)
    return "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode()


class Dashboard:
    """The state a browser is shown, read from a live session's blackboard, and the page's commands."""

    def __init__(self, session: LiveSession) -> None:
        self.session = session
        self._sub = session.board.subscribe([PHASE1_EVENT, PHASE2_RESULT, PHASE2_ERROR, ERRORS])
        self._story = _Story()
        if session.learned:
            self._story.points = [[round(float(v[0]), 4), round(float(v[1]), 4), 1] for v in session.memory.values]
        self._lock = threading.Lock()
        self._jpeg: dict[str, tuple[int, str]] = {}
        self._why: tuple[int, list[dict[str, Any]]] | None = None
        self._pair_postures: np.ndarray | None = None
        self._thumbs: dict[int, str] = {}
        self.token = secrets.token_urlsafe(24)
        self._rng = np.random.default_rng(session.pipe.config.phase2.test_seed)
        self.showcase = session.pipe.test_sets["showcase"].shown
        self.status = "running"
        self.closing = False

    def _update(self) -> None:
        with self._lock:
            for entry in self._sub.drain():
                if entry.name == PHASE1_EVENT:
                    for v in [*entry.value.get("earlier", []), entry.value]:
                        self._story.points.append([round(v["value"][0], 4), round(v["value"][1], 4), int(v["kept"])])
                elif entry.name == PHASE2_RESULT:
                    self._story.results.append(entry.value)
                elif entry.name == PHASE2_ERROR:
                    self._story.error_now = entry.value
                    self._story.error_series.append([round(entry.time, 3), round(entry.value, 3)])
                elif entry.name == ERRORS:
                    self._story.errors = list(entry.value)

    def _image(self, name: str) -> tuple[int, str] | None:
        entry = self.session.board.read(IMAGES[name])
        if entry is None:
            return None
        with self._lock:
            cached = self._jpeg.get(name)
            if cached is not None and cached[0] == entry.seq:
                return cached
        try:
            pixels = entry.value.image
        except Exception as err:  # noqa: BLE001 - a frame that cannot be rendered any more keeps the last image
            log.debug("no image for %s: %s", name, err)
            return cached
        encoded = (entry.seq, _jpeg(pixels))
        with self._lock:
            self._jpeg[name] = encoded
        return encoded

    def why(self) -> tuple[int, list[dict[str, Any]]] | None:
        """The newest twin percept's explanation (see :func:`~.why.explain`) and its seq; None before phase 2."""
        session = self.session
        entry = session.board.read(PERCEPT)
        if session.board.value(PHASE, 1) != 2 or entry is None or entry.value.frame.source != TWIN_FRAME:
            return None
        memory = session.memory
        if len(memory) == 0:
            return None
        with self._lock:
            if self._why is not None and self._why[0] == entry.seq:
                return self._why
            if self._pair_postures is None or len(self._pair_postures) != len(memory):
                self._pair_postures = np.asarray(session.pipe.codec.decode(memory.values)).reshape(len(memory), -1)
            postures = self._pair_postures
        blocks = explain(memory, entry.value.key, postures)
        direct = session.association.direct
        if direct is not None:
            blocks = [answered_directly(direct, entry.value.key), *blocks]
        thumbs = session.association.thumbnails
        for block in blocks:
            for pair in block["pairs"]:  # type: ignore[union-attr]
                i = pair["index"]
                if i < len(thumbs) and i not in self._thumbs:
                    self._thumbs[i] = _jpeg(thumbs[i], quality=85)
                pair["thumb"] = self._thumbs.get(i)
        result = (entry.seq, blocks)
        with self._lock:
            self._why = result
        return result

    def command(self, body: bytes) -> dict[str, Any]:
        """Check a command from the page and hand it to the user agent; what the page is told.

        Raises:
            CommandError: the run cannot take it now (409) or it is malformed (400, 413).
        """
        session = self.session
        user = session.user
        if user is None:
            raise CommandError(409, "there is no twin to drive: the imitator watches a video or a webcam")
        if session.board.closed:
            raise CommandError(409, "the run is over; start another live run to drive the twin")
        if session.board.value(PHASE, 1) != 2:
            raise CommandError(409, "the twin appears in phase 2: wait until the memory is full")
        state = session.board.value(TWIN.posture)
        base = user.posture if user.held and user.posture is not None else state.posture if state else REST_POSTURE
        command = parse_command(body, base=base, showcase=self.showcase, rng=self._rng)
        user.submit(command)
        return command.answer()

    def message(self, cursor: dict[str, Any]) -> dict[str, Any]:
        """The next message for a browser whose ``cursor`` tells what it already has (updated in place)."""
        self._update()
        session = self.session
        board = session.board
        with self._lock:
            points = self._story.points[cursor.get("points", 0) :]
            results = self._story.results[cursor.get("results", 0) :]
            series = self._story.error_series[cursor.get("series", 0) :]
            cursor["points"] = len(self._story.points)
            cursor["results"] = len(self._story.results)
            cursor["series"] = len(self._story.error_series)
            errors = list(self._story.errors)
            nmae = [r["nmae"] for r in self._story.results]
            error_now = self._story.error_now
        images = {}
        for name in IMAGES:
            got = self._image(name)
            if got is not None and cursor.get(name) != got[0]:
                images[name] = got[1]
                cursor[name] = got[0]
        why = self.why()
        if why is not None and cursor.get("why") != why[0]:
            cursor["why"] = why[0]
        else:
            why = None
        twin, learner = board.value(TWIN.posture), board.value(LEARNER.posture)
        phase = board.value(PHASE, 1)
        return {
            "status": self.status if not errors else "failed",
            "clock": session.live.clock,
            "phase": phase,
            "time_s": round(session.runner.now(), 2),
            "pairs": board.value(PAIRS, len(session.memory)),
            "capacity": session.memory.capacity,
            "points": points,
            "results": results,
            "shown": len(nmae),
            "to_show": session.sets.n_shown,
            "nmae_running": round(float(np.mean(nmae)), 3) if nmae else None,
            "error_now": None if error_now is None else round(error_now, 3),
            "error_series": series,
            "agents": session.runner.agent_summary(),
            "errors": errors,
            "images": images,
            "twin": None if twin is None else [round(float(a), 2) for a in twin.posture],
            "imitator": None if learner is None else [round(float(a), 2) for a in learner.posture],
            "user": board.value(USER_TWIN),
            "drivable": session.user is not None and phase == 2 and not board.closed,
            "why": None if why is None else why[1],
        }


def _controls(dashboard: Dashboard) -> str:
    """What the page needs to draw its controls: the token, the joints and their ranges, the showcase, photos."""
    return json.dumps(
        {
            "token": dashboard.token,
            "joints": [
                {"name": JOINT_NAMES[i], "lo": float(PAPER_RANGES_DEG[i, 0]), "hi": float(PAPER_RANGES_DEG[i, 1])}
                for i in MOVING_DOF
            ],
            "names": list(JOINT_NAMES),
            "showcase": len(dashboard.showcase),
            "mirror": bool(dashboard.session.pipe.config.phase1.mirror),
            "value_dim": int(dashboard.session.memory.value_dim),
            "photos": sorted(PHOTOS),
            "bodies": BODIES.names(),
            "twin_body": dashboard.session.pipe.config.body.twin_backend,
        }
    ).replace("<", "\\u003c")


def _release(streams: list[int]) -> None:
    streams[0] -= 1


def make_app(dashboard: Dashboard, allowed: frozenset[str] | None = LOCAL_NAMES) -> Any:
    """The Starlette app of the dashboard, answering only Host names in ``allowed`` (None: any)."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
    from starlette.routing import Route

    page = resources.files("mirror_imitation.apps.live").joinpath("static/index.html").read_text(encoding="utf-8")
    page = page.replace("__CONTROLS__", _controls(dashboard))

    async def index(request: Request) -> HTMLResponse:
        return HTMLResponse(page, headers={"Cache-Control": "no-store", **FRAME_HEADERS})

    async def state(request: Request) -> JSONResponse:
        return JSONResponse(dashboard.message({}))

    async def command(request: Request) -> Response:
        try:
            check_command_request(request.headers, dashboard.token)
            body = await read_body(request.headers.get("content-length"), request.stream())
            return JSONResponse(dashboard.command(body))
        except CommandError as err:
            return PlainTextResponse(f"error: {err}", status_code=err.status)

    streams = [0]  # open /events streams (the event loop is one thread)

    async def events(request: Request) -> Response:
        if streams[0] >= MAX_STREAMS:
            return PlainTextResponse(
                f"error: the dashboard streams to at most {MAX_STREAMS} pages at once; close another tab and reload",
                status_code=503,
                headers={"Retry-After": "5"},
            )

        async def stream() -> AsyncIterator[str]:
            cursor: dict[str, Any] = {}
            try:
                while not dashboard.closing:
                    if await request.is_disconnected():
                        return
                    yield f"data: {json.dumps(dashboard.message(cursor))}\n\n"
                    await asyncio.sleep(TICK_S)
            finally:
                release()

        body = stream()
        streams[0] += 1
        release = weakref.finalize(body, _release, streams)  # once: at the end, or when a stream never started is gone
        return StreamingResponse(body, media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

    routes = [
        Route("/", index),
        Route("/state", state),
        Route("/events", events),
        Route("/command", command, methods=["POST"]),
    ]
    return HostGuard(Starlette(routes=routes), allowed)


class DashboardServer:
    """uvicorn serving a :class:`Dashboard` in a background thread, on an already bound socket."""

    def __init__(self, sock: socket.socket, host: str = "127.0.0.1") -> None:
        self.sock = sock
        self.allowed = allowed_hosts(host)
        host, port = sock.getsockname()[:2]
        self.url = f"http://{host if ':' not in host else f'[{host}]'}:{port}/"
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self.dashboard: Dashboard | None = None

    def start(self, dashboard: Dashboard) -> None:
        """Serve ``dashboard`` until :meth:`stop`."""
        import uvicorn

        self.dashboard = dashboard
        self._server = uvicorn.Server(server_config(make_app(dashboard, self.allowed)))
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self.sock]}, name="dashboard")
        self._thread.daemon = True
        self._thread.start()

    def stop(self) -> None:
        """Close every stream and stop the server."""
        if self.dashboard is not None:
            self.dashboard.closing = True
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(10)
        self.sock.close()
