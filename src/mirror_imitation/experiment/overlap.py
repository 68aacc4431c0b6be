"""Render in worker processes while the main process encodes: phase 1's frames and phase 2's twin images.

:func:`observe_overlapped` gives exactly the frames of
:func:`~mirror_imitation.experiment.phase1.observe` (the same postures, keys
and values, in the same order), but the images are rendered by
:class:`RenderWorkers`: processes that each build their own body from
(backend, appearance, camera, scene) and render the chunks of postures they are
sent, while the main process encodes the chunk before. A rendered image is a
pure function of (backend, appearance, camera, scene, posture) (the same posture
gives the same pixels in any process), so the keys do not change.

The main process's body still takes every posture (babbling moves it) but
renders nothing. Chunks are sent ahead only as far as the frame limit, and
when the consumer stops early (the memory is full) the body is put back at
the last posture the sequential path would have taken, so the body ends
where it would have.

:func:`rendered_chunks` renders a fixed list of postures the same way (the
twin's test postures in phase 2).

A worker that dies (killed, out of memory) or fails stops the phase with a
:class:`RenderWorkerError` naming it; nothing has been written by then.
Workers ignore Ctrl-C: the main process stops them and says how to resume.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import signal
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from mirror_imitation.experiment.frames import Frame, encode_frames
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body, make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene

JOIN_SECONDS = 5.0
"""How long closing waits for a worker to exit before it is terminated."""


class RenderWorkerError(RuntimeError):
    """A render worker died or failed; phase 1 cannot go on."""


def _render_loop(
    conn: multiprocessing.connection.Connection,
    backend: str,
    appearance: Appearance,
    camera: Camera,
    scene: Scene | None = None,
) -> None:
    """A worker's life: build the body, then render each chunk of postures it receives until ``None``.

    The worker ignores Ctrl-C (SIGINT, which a terminal sends to the whole
    process group): the main process handles it and stops the worker, which
    also ends when the main process goes away (its pipe closes).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        body = make_body(backend, appearance, camera, scene)
    except Exception as err:
        conn.send(("error", f"could not build body {backend!r}: {err}"))
        return
    conn.send(("ready", camera.size))
    try:
        while True:
            postures = conn.recv()
            if postures is None:
                return
            try:
                images = []
                for posture in postures:
                    body.set_posture(posture)
                    images.append(body.render())
                conn.send(("images", np.stack(images)))
            except Exception as err:
                conn.send(("error", f"rendering failed: {err}"))
                return
    except (EOFError, OSError):
        return
    finally:
        body.close()


class RenderWorkers:
    """``n`` render processes, each with its own body; chunks go to them in turn (round robin).

    Use as a context manager; :meth:`submit` sends a chunk of postures to the
    next worker and :meth:`collect` takes the images of the oldest chunk sent.
    """

    def __init__(
        self, n: int, backend: str, appearance: Appearance, camera: Camera, scene: Scene | None = None
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"render workers must be a positive integer, got {n!r}")
        ctx = multiprocessing.get_context("spawn")
        self._conns: list[multiprocessing.connection.Connection] = []
        self._procs: list[Any] = []
        self._pending: deque[int] = deque()
        self._next = 0
        self.backend = backend
        try:
            for i in range(n):
                parent, child = ctx.Pipe()
                proc = ctx.Process(
                    target=_render_loop,
                    args=(child, backend, appearance, camera, scene),
                    name=f"mirror-imitation-render-{i}",
                    daemon=True,
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            for i in range(n):
                self._receive(i, "ready")
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        """The workers' process ids."""
        return [int(p.pid) for p in self._procs]

    def _dead(self, i: int) -> RenderWorkerError:
        proc = self._procs[i]
        proc.join(timeout=1.0)
        code = proc.exitcode
        return RenderWorkerError(
            f"render worker {i} (pid {proc.pid}, body {self.backend!r}) died"
            + (f" with exit code {code}" if code is not None else "")
            + "; the run stopped and nothing was saved; run again (or with --render-workers 0)"
        )

    def _receive(self, i: int, kind: str) -> Any:
        try:
            tag, payload = self._conns[i].recv()
        except (EOFError, OSError):
            raise self._dead(i) from None
        if tag == "error":
            raise RenderWorkerError(f"render worker {i} (body {self.backend!r}): {payload}")
        if tag != kind:
            raise RenderWorkerError(f"render worker {i} sent {tag!r} where {kind!r} was expected")
        return payload

    def submit(self, postures: list[np.ndarray]) -> None:
        """Send a chunk of postures to the next worker."""
        i = self._next
        try:
            self._conns[i].send(postures)
        except (BrokenPipeError, OSError):
            raise self._dead(i) from None
        self._pending.append(i)
        self._next = (i + 1) % len(self._conns)

    def collect(self) -> np.ndarray:
        """The rendered images (N, H, W, 3) uint8 of the oldest chunk submitted."""
        if not self._pending:
            raise RuntimeError("no chunk was submitted")
        return np.asarray(self._receive(self._pending.popleft(), "images"))

    def close(self) -> None:
        """Stop every worker (idempotent): ask, wait, then terminate any that is still running."""
        for conn in self._conns:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=JOIN_SECONDS)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=JOIN_SECONDS)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
        self._pending.clear()

    def __enter__(self) -> RenderWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rendered_chunks(
    body: Body, backend: str, postures: np.ndarray, *, chunk: int, workers: int = 1
) -> Iterator[np.ndarray]:
    """The images (n, H, W, 3) of ``postures``, ``chunk`` at a time, rendered by ``workers`` ``backend`` processes.

    Each worker builds a body with ``body``'s appearance, camera and scene
    (``body`` itself renders nothing); up to ``workers`` chunks are rendered
    ahead of the one the caller is working on. The images are those ``body``
    would render, bit for bit.
    """
    parts = [list(postures[i : i + chunk]) for i in range(0, len(postures), chunk)]
    with RenderWorkers(workers, backend, body.appearance, body.camera, getattr(body, "scene", None)) as pool:
        sent = 0
        for part in parts[: workers + 1]:
            pool.submit(part)
            sent += 1
        for _ in parts:
            images = pool.collect()
            if sent < len(parts):
                pool.submit(parts[sent])
                sent += 1
            yield images


def _chunks(stream: Iterator[np.ndarray], limit: int, chunk: int) -> Iterator[list[np.ndarray]]:
    """The posture stream cut as :func:`~mirror_imitation.experiment.phase1.observe` cuts it, up to ``limit``."""
    taken = 0
    while taken < limit:
        batch = []
        for posture in stream:
            batch.append(posture)
            if len(batch) == min(chunk, limit - taken):
                break
        if not batch:
            return
        taken += len(batch)
        yield batch


def observe_overlapped(
    body: Body,
    backend: str,
    encoder: ImageEncoder,
    codec: PostureCodec,
    postures: Iterable[np.ndarray],
    *,
    limit: int,
    chunk: int,
    workers: int = 1,
    flip: bool = False,
) -> Iterator[Frame]:
    """The frames of :func:`~mirror_imitation.experiment.phase1.observe`, rendered by ``workers`` processes.

    ``body`` is the main process's body (the posture stream moves it); each
    worker builds a ``backend`` body with ``body``'s appearance, camera and scene.
    Up to ``workers`` chunks are rendered ahead of the one being encoded.
    """
    chunks = _chunks(iter(postures), limit, chunk)
    sent: deque[list[np.ndarray]] = deque()
    index = 0
    current: list[np.ndarray] | None = None
    with RenderWorkers(workers, backend, body.appearance, body.camera, getattr(body, "scene", None)) as pool:
        try:
            for batch in chunks:
                sent.append(batch)
                pool.submit(batch)
                if len(sent) > workers:
                    break
            while sent:
                current = sent.popleft()
                images = pool.collect()
                ahead = next(chunks, None)
                if ahead is not None:
                    sent.append(ahead)
                    pool.submit(ahead)
                for frame in encode_frames(index, current, images, encoder, codec, flip):
                    if frame.index >= limit:
                        return
                    yield frame
                    index += 1
        finally:
            if current is not None and sent:
                body.set_posture(current[-1])
