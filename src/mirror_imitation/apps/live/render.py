"""Rendering in a separate process, for the wall clock.

PyBullet's software renderer holds the GIL while it draws (measured here: a
thread that ticks every 20 ms ticks every 68 ms on average while another
thread renders, but every 22 ms while another thread runs the ViT in
onnxruntime). A camera agent that renders in a thread therefore stalls the
body's control loop and every other Python agent. :class:`RenderProcess`
owns its own body in a child process; the camera's thread only waits on a
pipe, which releases the GIL. The same posture gives the same pixels in any
process, so the frames do not change. The child ignores Ctrl-C: the run
stops it when it ends (interrupted or not).
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import threading
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0


def _serve(conn: Connection, backend: str, appearance: Appearance, camera: Camera, scene: Scene | None = None) -> None:
    """The child's life: build the body, then render each posture it receives until ``None`` or the pipe closes.

    The child ignores Ctrl-C (SIGINT, which a terminal sends to the whole
    process group), so it renders on until the run, which handles Ctrl-C,
    stops it; it also ends when the parent goes away (its pipe closes).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        body = make_body(backend, appearance, camera, scene)
    except Exception as err:  # noqa: BLE001 - the parent reports it
        conn.send(("error", f"{type(err).__name__}: {err}"))
        return
    conn.send(("ready", None))
    try:
        while True:
            posture = conn.recv()
            if posture is None:
                break
            try:
                body.set_posture(posture)
                conn.send(("image", body.render()))
            except Exception as err:  # noqa: BLE001 - the parent raises it in the camera agent
                conn.send(("error", f"{type(err).__name__}: {err}"))
    except (EOFError, OSError):
        pass
    finally:
        body.close()


class RenderProcess:
    """A body of ``backend`` with this appearance, camera and scene, rendered in a child process."""

    def __init__(self, backend: str, appearance: Appearance, camera: Camera, scene: Scene | None = None) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, backend, appearance, camera, scene), daemon=True)
        self._proc.start()
        child.close()
        self._lock = threading.Lock()
        if not self._conn.poll(START_TIMEOUT_S):
            self.close()
            raise RuntimeError(f"the render process did not start within {START_TIMEOUT_S:.0f} s")
        kind, message = self._conn.recv()
        if kind != "ready":
            self.close()
            raise RuntimeError(f"the render process could not build the body: {message}")

    def render(self, posture: np.ndarray) -> np.ndarray:
        """The camera's image of the body in ``posture``."""
        with self._lock:
            self._conn.send(np.asarray(posture, dtype=np.float64))
            kind, payload = self._conn.recv()
        if kind != "image":
            raise RuntimeError(f"the render process failed: {payload}")
        return payload

    def close(self) -> None:
        """Stop the child process (idempotent)."""
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        self._proc.join(5)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
        self._conn.close()

    def __enter__(self) -> RenderProcess:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
