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

Both take ``workers`` as a count (a pool is started and closed around the
phase) or as a running :class:`RenderWorkers` pool: ``run`` starts one pool
before it builds the pipeline, so the workers start while the encoder loads,
build the learner's and the twin's bodies in the background, and serve both
phases without starting again. Chunks still in flight when phase 1 stops are
dropped (:meth:`RenderWorkers.abandon`), and closing terminates a worker that
is still rendering rather than waiting for images nobody reads.

A worker that dies (killed, out of memory) or fails stops the phase with a
:class:`RenderWorkerError` naming it; nothing has been written by then.
The workers ignore Ctrl-C: the main process stops them and says how to resume.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import pickle
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from mirror_imitation.children import Child, ChildGone, serve
from mirror_imitation.experiment.frames import Frame, encode_frames
from mirror_imitation.experiment.workercount import check_workers
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body, make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene


class RenderWorkerError(RuntimeError):
    """A render worker died or failed; phase 1 cannot go on."""


def _render_loop(conn: multiprocessing.connection.Connection, backend: str) -> None:
    """A worker's life: build a body for each view it is sent, render each chunk of postures, until ``None``.

    Messages in: ``("view", id, appearance, camera, scene, body)`` builds a
    body of backend ``body`` (``None``: the pool's ``backend``; answered
    ``("built", id)``), ``("render", id, postures)`` renders with
    that body (answered ``("images", array)``), ``None`` ends; an error is
    answered ``("error", text)`` and ends the worker. The worker ignores Ctrl-C
    and dies with the main process (:mod:`mirror_imitation.children`).
    """
    bodies: dict[int, Body] = {}

    def handle(message: tuple[Any, ...]) -> tuple[str, Any]:
        if message[0] == "view":
            _, view, appearance, camera, scene, body = message
            try:
                bodies[view] = make_body(body or backend, appearance, camera, scene)
            except Exception as err:
                return ("error", f"could not build body {body or backend!r}: {err}")
            return ("built", view)
        _, view, postures = message
        try:
            images = []
            for posture in postures:
                bodies[view].set_posture(posture)
                images.append(bodies[view].render())
            return ("images", np.stack(images))
        except Exception as err:
            return ("error", f"rendering failed: {err}")

    try:
        serve(conn, handle, stop_on_error=True)
    finally:
        for body in bodies.values():
            body.close()


class RenderWorkers:
    """``n`` render processes of one body ``backend``; chunks go to them in turn (round robin).

    Each worker keeps a body per *view* (appearance, camera, scene, and a
    backend other than the pool's for a twin of another body): a pool
    started once serves phase 1's mirror view and phase 2's twin alike
    (:meth:`view` registers one and has every worker build it). Given a view
    at construction, the pool waits until every worker has built it (so a
    body that cannot be built fails here) and :meth:`submit` uses it by
    default; without one, construction returns at once and the workers start
    in the background (start a pool early, then use it).

    Use as a context manager; :meth:`submit` sends a chunk of postures to the
    next worker, :meth:`collect` takes the images of the oldest chunk sent and
    :meth:`abandon` drops the chunks still in flight (their images are read
    and thrown away later, so the pool can be used again at once).
    """

    def __init__(
        self,
        n: int,
        backend: str,
        appearance: Appearance | None = None,
        camera: Camera | None = None,
        scene: Scene | None = None,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"render workers must be a positive integer, got {n!r}")
        check_workers(n, "the number of render workers")
        self._children: list[Child] = []
        self._replies: list[deque[str]] = []
        self._pending: deque[int] = deque()
        self._views: dict[bytes, int] = {}
        self._next = 0
        self.backend = backend
        self.default_view: int | None = None
        try:
            for i in range(n):
                self._children.append(Child(_render_loop, (backend,), name=f"mirror-imitation-render-{i}"))
                self._replies.append(deque(["ready"]))
            if camera is not None:
                self.default_view = self.view(appearance or Appearance(), camera, scene)
                self.wait()
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return len(self._children)

    @property
    def pids(self) -> list[int]:
        """The workers' process ids."""
        return [child.pid for child in self._children]

    @property
    def _procs(self) -> list[multiprocessing.process.BaseProcess]:
        """The workers' processes."""
        return [child.process for child in self._children]

    def view(
        self, appearance: Appearance, camera: Camera, scene: Scene | None = None, backend: str | None = None
    ) -> int:
        """The id of a view (every worker builds its body, once, in the background); ``backend``: a body
        backend other than the pool's."""
        backend = None if backend == self.backend else backend
        key = pickle.dumps((appearance, camera, scene) if backend is None else (appearance, camera, scene, backend))
        if key not in self._views:
            self._views[key] = len(self._views)
            for i in range(len(self._children)):
                self._send(i, ("view", self._views[key], appearance, camera, scene, backend), "built")
        return self._views[key]

    def view_of(self, body: Body, backend: str | None = None) -> int:
        """The id of ``body``'s view (its appearance, camera and scene; ``backend``: its body backend if not the pool's)."""
        return self.view(body.appearance, body.camera, getattr(body, "scene", None), backend)

    def wait(self) -> None:
        """Block until every worker has started and built the views registered so far (a body that cannot be
        built fails here); nothing may be in flight."""
        if self._pending:
            raise RuntimeError("collect or abandon the chunks in flight before waiting")
        for i in range(len(self._children)):
            self._drain(i)

    def _dead(self, i: int) -> RenderWorkerError:
        child = self._children[i]
        return RenderWorkerError(
            f"render worker {i} (pid {child.pid}, body {self.backend!r}) died"
            + child.exit_note()
            + "; the run stopped and nothing was saved; run again (or with --render-workers 0)"
        )

    def _send(self, i: int, message: Any, reply: str) -> None:
        try:
            self._children[i].send(message)
        except ChildGone:
            raise self._dead(i) from None
        self._replies[i].append(reply)

    def _receive(self, i: int) -> Any:
        """Worker ``i``'s next reply, checked against the one expected."""
        kind = self._replies[i].popleft()
        try:
            tag, payload = self._children[i].recv()
        except ChildGone:
            raise self._dead(i) from None
        if tag == "error":
            raise RenderWorkerError(f"render worker {i} (body {self.backend!r}): {payload}")
        if tag != kind.removeprefix("dropped "):
            raise RenderWorkerError(f"render worker {i} sent {tag!r} where {kind!r} was expected")
        return payload

    def _drain(self, i: int, until_images: bool = False) -> Any:
        """Read worker ``i``'s replies up to (with ``until_images``) its next wanted images, or all of them."""
        while self._replies[i]:
            wanted = self._replies[i][0] == "images"
            payload = self._receive(i)
            if wanted and until_images:
                return payload
        return None

    def submit(self, postures: list[np.ndarray], view: int | None = None) -> None:
        """Send a chunk of postures to the next worker, to be rendered in ``view`` (default: the pool's)."""
        view = self.default_view if view is None else view
        if view is None:
            raise ValueError("this pool was started without a view: pass view=pool.view(...)")
        i = self._next
        self._send(i, ("render", view, postures), "images")
        self._pending.append(i)
        self._next = (i + 1) % len(self._children)

    def collect(self) -> np.ndarray:
        """The rendered images (N, H, W, 3) uint8 of the oldest chunk submitted."""
        if not self._pending:
            raise RuntimeError("no chunk was submitted")
        return np.asarray(self._drain(self._pending.popleft(), until_images=True))

    def abandon(self) -> None:
        """Forget the chunks still in flight: their images are read (and dropped) before the next ones."""
        for i in self._pending:
            replies = self._replies[i]
            index = next(k for k, r in enumerate(replies) if r == "images")
            replies[index] = "dropped images"
        self._pending.clear()

    def close(self) -> None:
        """Stop every worker (idempotent): ask one that is idle, terminate one still starting, building or
        rendering (what it would send is not wanted)."""
        for child, replies in zip(self._children, self._replies, strict=True):
            child.begin_stop(ask=not replies)
        for child in self._children:
            child.end_stop()
        self._children, self._replies = [], []
        self._pending.clear()

    def __enter__(self) -> RenderWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


RenderWorkersOrCount = int | RenderWorkers
"""Render workers as the phases take them: a count (a pool of that many is started and closed) or a
running :class:`RenderWorkers` pool shared by the phases (0: render in this process)."""


@contextmanager
def pool_for(workers: RenderWorkersOrCount, backend: str, body: Body) -> Iterator[tuple[RenderWorkers, int]]:
    """A pool to render ``body``'s view and that view's id: ``workers`` itself, or a new pool of that many."""
    if isinstance(workers, RenderWorkers):
        yield workers, workers.view_of(body, backend)
        return
    with RenderWorkers(workers, backend, body.appearance, body.camera, getattr(body, "scene", None)) as pool:
        yield pool, 0


def rendered_chunks(
    body: Body, backend: str, postures: np.ndarray, *, chunk: int, workers: RenderWorkersOrCount = 1
) -> Iterator[np.ndarray]:
    """The images (n, H, W, 3) of ``postures``, ``chunk`` at a time, rendered by ``workers`` ``backend`` processes.

    Each worker renders with a body of ``body``'s appearance, camera and scene
    (``body`` itself renders nothing); up to one chunk a worker is rendered
    ahead of the one the caller is working on. The images are those ``body``
    would render, bit for bit.
    """
    return (images for _, images in rendered_sets(body, backend, [postures], chunk=chunk, workers=workers))


def rendered_sets(
    body: Body, backend: str, sets: Sequence[np.ndarray], *, chunk: int, workers: RenderWorkersOrCount = 1
) -> Iterator[tuple[int, np.ndarray]]:
    """:func:`rendered_chunks` of several posture sets in one stream: (set index, images) of each set's
    chunks in order, the next set's first chunks rendered while the last ones of a set are encoded (chunks
    are cut within each set, so each set's chunks are those of :func:`rendered_chunks`)."""
    parts = [
        (k, list(postures[i : i + chunk])) for k, postures in enumerate(sets) for i in range(0, len(postures), chunk)
    ]
    with pool_for(workers, backend, body) as (pool, view):
        sent = 0
        try:
            for _, part in parts[: len(pool) + 1]:
                pool.submit(part, view)
                sent += 1
            for k, _ in parts:
                images = pool.collect()
                if sent < len(parts):
                    pool.submit(parts[sent][1], view)
                    sent += 1
                yield k, images
        finally:
            pool.abandon()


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
    workers: RenderWorkersOrCount = 1,
    flip: bool = False,
) -> Iterator[Frame]:
    """The frames of :func:`~mirror_imitation.experiment.phase1.observe`, rendered by ``workers`` processes.

    ``body`` is the main process's body (the posture stream moves it); each
    worker renders with a ``backend`` body of ``body``'s appearance, camera and
    scene. Up to one chunk a worker is rendered ahead of the one being encoded.
    """
    chunks = _chunks(iter(postures), limit, chunk)
    sent: deque[list[np.ndarray]] = deque()
    index = 0
    current: list[np.ndarray] | None = None
    with pool_for(workers, backend, body) as (pool, view):
        try:
            for batch in chunks:
                sent.append(batch)
                pool.submit(batch, view)
                if len(sent) > len(pool):
                    break
            while sent:
                current = sent.popleft()
                images = pool.collect()
                ahead = next(chunks, None)
                if ahead is not None:
                    sent.append(ahead)
                    pool.submit(ahead, view)
                for frame in encode_frames(index, current, images, encoder, codec, flip):
                    if frame.index >= limit:
                        return
                    yield frame
                    index += 1
        finally:
            pool.abandon()
            if current is not None and sent:
                body.set_posture(current[-1])
