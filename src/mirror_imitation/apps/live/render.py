"""Rendering in a separate process, for the wall clock.

PyBullet's software renderer holds the GIL while it draws (measured here: a
thread that ticks every 20 ms ticks every 68 ms on average while another
thread renders, but every 22 ms while another thread runs the ViT in
onnxruntime). A camera agent that renders in a thread therefore stalls the
body's control loop and every other Python agent. :class:`RenderProcess`
owns its own body in a child process; the camera's thread only waits on a
pipe, which releases the GIL. The same posture gives the same pixels in any
process, so the frames do not change. The child ignores Ctrl-C (the run
stops it when it ends, interrupted or not) and dies with the run
(:mod:`mirror_imitation.children`).
"""

from __future__ import annotations

import logging
import threading
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mirror_imitation.children import Child, ChildGone, serve
from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0


def _serve(conn: Connection, backend: str, appearance: Appearance, camera: Camera, scene: Scene | None = None) -> None:
    """The child's life: build the body, then render each posture it receives until ``None`` or the pipe closes.

    A body that cannot be built is answered ``("error", text)`` instead of ``("ready", None)``; a posture
    that cannot be rendered is answered ``("error", text)`` and the child renders on. The child ignores
    Ctrl-C and dies with the run (:mod:`mirror_imitation.children`).
    """
    try:
        body = make_body(backend, appearance, camera, scene)
    except Exception as err:  # noqa: BLE001 - the parent reports it
        conn.send(("error", f"{type(err).__name__}: {err}"))
        return

    def handle(posture: np.ndarray) -> tuple[str, Any]:
        body.set_posture(posture)
        return ("image", body.render())

    try:
        serve(conn, handle, stop_on_error=False)
    finally:
        body.close()


class RenderProcess:
    """A body of ``backend`` with this appearance, camera and scene, rendered in a child process."""

    def __init__(self, backend: str, appearance: Appearance, camera: Camera, scene: Scene | None = None) -> None:
        self._child = Child(_serve, (backend, appearance, camera, scene), name="mirror-imitation-live-render")
        self._lock = threading.Lock()
        try:
            kind, message = self._child.recv(START_TIMEOUT_S)
        except (TimeoutError, ChildGone) as err:
            self.close()
            raise RuntimeError(f"the render process did not start within {START_TIMEOUT_S:.0f} s") from (
                None if isinstance(err, TimeoutError) else err
            )
        if kind != "ready":
            self.close()
            raise RuntimeError(f"the render process could not build the body: {message}")

    def render(self, posture: np.ndarray) -> np.ndarray:
        """The camera's image of the body in ``posture``."""
        with self._lock:
            try:
                self._child.send(np.asarray(posture, dtype=np.float64))
                kind, payload = self._child.recv()
            except ChildGone as err:
                raise RuntimeError(f"the render process failed: {err}") from None
        if kind != "image":
            raise RuntimeError(f"the render process failed: {payload}")
        return payload  # type: ignore[no-any-return]

    def close(self) -> None:
        """Stop the child process (idempotent)."""
        self._child.stop()

    def __enter__(self) -> RenderProcess:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
