"""Phase 1 of the paper (Algorithm 1): learning at the mirror, one frame at a time.

The robot babbles towards G(z) for random latent points z in [-r, r]^k and,
at every frame of the movement, sees itself in the mirror (key k = F(image))
and feels its posture (value v = H(posture)); the pair is stored when the
memory's answer A(k) is more than eps from v, until the memory holds t pairs.

The decision is one per-frame step, :class:`Phase1Step`, shared by every
mode: :func:`run_phase1` feeds it frames observed in the simulator (with
chunked encoding, :func:`observe`, which gives bit for bit the frames of
encoding one by one), :func:`replay` feeds it recorded frames, and the live
mode feeds it from its agents. Each step emits a :class:`Phase1Event` to
sinks: a progress bar, the :class:`Phase1Recorder`, later a dashboard.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import RANGE_SPAN_DEG, as_postures
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.frames import Frame, encode_frames
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import DEFAULT_BODY, Body
from mirror_imitation.sim.motion import joint_path

ENCODE_CHUNK = 8
"""Frames rendered before they are encoded together (does not change any result)."""


@dataclass(frozen=True)
class Phase1Event:
    """What one step decided: the frame, whether its pair was ``kept``, the pairs now stored."""

    frame: Frame
    kept: bool
    pairs: int
    full: bool


Sink = Callable[[Phase1Event], None]
"""Receives every :class:`Phase1Event` (progress bars, recorders, dashboards)."""


class Phase1Step:
    """Algorithm 1's step: offer a frame's (key, value) to the memory, record the decision, tell the sinks."""

    def __init__(self, memory: AssociativeMemory, sinks: Sequence[Sink] = ()) -> None:
        self.memory = memory
        self.sinks = list(sinks)

    @property
    def done(self) -> bool:
        """Whether the memory holds its t pairs."""
        return self.memory.full

    def __call__(self, frame: Frame) -> Phase1Event:
        """Decide one frame; an error if the memory is already full."""
        if self.memory.full:
            raise RuntimeError(f"phase 1 is done: the memory holds its {self.memory.capacity} pairs")
        kept = self.memory.offer(frame.key, frame.value)
        event = Phase1Event(frame, kept, len(self.memory), self.memory.full)
        for sink in self.sinks:
            sink(event)
        return event


@dataclass
class Phase1Record:
    """What happened at the mirror: every frame's posture and value, which pairs were kept,
    and (when asked for, e.g. to calibrate) every frame's key."""

    postures: np.ndarray
    values: np.ndarray
    kept: np.ndarray
    cap_hit: bool
    seconds: float
    keys: np.ndarray | None = None

    def save(self, path: str | Path, **extra: np.ndarray) -> None:
        """Write the record (and ``extra`` arrays) to an ``.npz`` file atomically."""
        info = np.array([self.cap_hit, self.seconds])
        if self.keys is not None:
            extra = {**extra, "keys": self.keys}
        fileio.write_npz(path, postures=self.postures, values=self.values, kept=self.kept, info=info, **extra)


@dataclass
class Phase1Recorder:
    """A sink that keeps every frame's posture, value and decision (and, if asked, its key)."""

    keep_keys: bool = False
    postures: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    kept: list[bool] = field(default_factory=list)
    keys: list[np.ndarray] = field(default_factory=list)

    def __call__(self, event: Phase1Event) -> None:
        self.postures.append(event.frame.posture)
        self.values.append(event.frame.value)
        self.kept.append(event.kept)
        if self.keep_keys:
            self.keys.append(event.frame.key)

    def record(self, cap_hit: bool, seconds: float) -> Phase1Record:
        """The frames seen so far as a :class:`Phase1Record`."""
        if not self.postures:
            raise RuntimeError("phase 1 saw no frame")
        keys = np.stack(self.keys) if self.keep_keys else None
        return Phase1Record(np.stack(self.postures), np.stack(self.values), np.array(self.kept), cap_hit, seconds, keys)


def latent_path(
    codec: PostureCodec, start: np.ndarray, goal: np.ndarray, step_deg: float, resolution: int = 256
) -> np.ndarray:
    """Postures G(z) along the straight latent segment start -> goal, about ``step_deg`` apart.

    The segment is decoded finely and a posture is kept whenever some joint
    has moved ``step_deg`` since the last one kept; the goal's posture ends the path.
    """
    s = np.linspace(0.0, 1.0, resolution)[1:, None]
    fine = as_postures(codec.decode(start[None] + s * (goal - start)[None]))
    kept, last = [], as_postures(codec.decode(start))[0]
    for posture in fine[:-1]:
        if np.max(np.abs(posture - last)) >= step_deg:
            kept.append(posture)
            last = posture
    kept.append(fine[-1])
    return np.stack(kept)


def babbling_postures(
    body: Body,
    codec: PostureCodec,
    rng: np.random.Generator,
    step_deg: float,
    first: np.ndarray | None = None,
    path: str = "joint",
    latent_range: float = 1.0,
    goals: np.ndarray | None = None,
    cover: int = 0,
) -> Iterator[np.ndarray]:
    """Move ``body`` as it babbles and yield each posture it takes, starting with the current one.

    Each movement goes to G(z) for a fresh z uniform in [-r, r]^k (r =
    ``latent_range``; the paper's r is 1) or, when ``goals`` (postures, N x
    10) are given, to one of them drawn at random (the robot's own motor
    repertoire); ``first`` (latent points) are visited before the random
    ones. ``path="joint"`` moves along a straight line in joint space (the
    robot's motor control, see :func:`~mirror_imitation.sim.motion.joint_path`);
    ``path="latent"`` along a straight line in the latent space, taking G(z)
    at each step, so every posture passed lies on the codec's manifold (the
    first movement, from the rest pose, is always a joint-space one). A
    movement that goes nowhere (the goal is where the body is) still gives
    one frame, so the stream never stalls. With ``cover`` > 1 each goal
    posture is the one of ``cover`` random candidates farthest (per arm,
    range-normalised L1) from the goals visited so far: the babbling spreads
    over the repertoire, and the stream still depends only on the seed.
    """
    yield body.posture
    queue = [] if first is None else list(np.atleast_2d(first))
    here: np.ndarray | None = None
    visited = [body.posture / RANGE_SPAN_DEG]
    while True:
        goal: np.ndarray | None = None
        if queue:
            z = queue.pop(0)
        elif goals is not None:
            if cover > 1:
                picks = goals[rng.integers(len(goals), size=cover)]
                seen = np.stack(visited)
                goal = picks[int(np.argmax([_arm_gap(c / RANGE_SPAN_DEG, seen) for c in picks]))]
                visited.append(goal / RANGE_SPAN_DEG)
            else:
                goal = goals[int(rng.integers(len(goals)))]
            z = codec.encode(goal)
        else:
            z = rng.uniform(-latent_range, latent_range, codec.latent_dim)
        if path == "latent" and here is not None:
            postures = latent_path(codec, here, z, step_deg)
        else:
            postures = joint_path(body.posture, codec.decode(z) if goal is None else goal, step_deg)
        for posture in postures:
            yield body.set_posture(posture)
        if len(postures) == 0:
            yield body.posture
        here = z


def _arm_gap(candidate: np.ndarray, seen: np.ndarray) -> float:
    """The two arms' distances (L1, range-normalised) to their nearest seen arm posture, summed."""
    right = np.abs(seen[:, :5] - candidate[:5]).sum(axis=1).min()
    left = np.abs(seen[:, 5:] - candidate[5:]).sum(axis=1).min()
    return float(right + left)


def observe(
    body: Body,
    encoder: ImageEncoder,
    codec: PostureCodec,
    postures: Iterable[np.ndarray],
    *,
    limit: int,
    chunk: int = ENCODE_CHUNK,
    flip: bool = False,
) -> Iterator[Frame]:
    """Frames of a posture stream that moves ``body``: render each posture, encode images in chunks.

    At most ``limit`` frames. Rendering ``chunk`` frames before encoding them
    together gives the same keys as encoding each alone (the encoders are
    batch-independent), so the frames do not depend on ``chunk``. With
    ``flip`` every rendered frame is followed by its flipped twin (see
    :func:`~mirror_imitation.experiment.frames.encode_frames`).
    """
    stream = iter(postures)
    index = 0
    per_image = 2 if flip else 1
    while index < limit:
        batch, images = [], []
        want = min(chunk, -(-(limit - index) // per_image))
        for posture in stream:
            batch.append(posture)
            images.append(body.render())
            if len(batch) == want:
                break
        if not batch:
            return
        for frame in encode_frames(index, batch, np.stack(images), encoder, codec, flip):
            if frame.index >= limit:
                return
            yield frame
            index += 1


def observe_in(
    body: Body,
    encoder: ImageEncoder,
    codec: PostureCodec,
    postures: Iterable[np.ndarray],
    *,
    limit: int,
    render_workers: int = 0,
    backend: str = DEFAULT_BODY,
    flip: bool = False,
) -> Iterator[Frame]:
    """The frames of :func:`observe`, rendered here or (``render_workers`` > 0) by that many ``backend`` processes."""
    if not render_workers:
        return observe(body, encoder, codec, postures, limit=limit, flip=flip)
    from mirror_imitation.experiment.overlap import observe_overlapped

    return observe_overlapped(
        body, backend, encoder, codec, postures, limit=limit, chunk=ENCODE_CHUNK, workers=render_workers, flip=flip
    )


def replay(frames: Iterable[Frame], memory: AssociativeMemory, sinks: Sequence[Sink] = ()) -> int:
    """Feed frames through :class:`Phase1Step` until the memory is full; the number of frames used."""
    step = Phase1Step(memory, sinks)
    used = 0
    for frame in frames:
        used += 1
        if step(frame).full:
            break
    return used


def record_frames(
    frames: Iterator[Frame], memory: AssociativeMemory, sinks: Sequence[Sink] = (), keep_keys: bool = False
) -> Phase1Record:
    """Phase 1 over a frame source: :func:`replay` until the memory is full, then close ``frames``; the record."""
    t0 = time.perf_counter()
    recorder = Phase1Recorder(keep_keys=keep_keys)
    with closing(frames):  # type: ignore[type-var]
        replay(frames, memory, [recorder, *sinks])
    return recorder.record(not memory.full, time.perf_counter() - t0)


def run_phase1(
    body: Body,
    encoder: ImageEncoder,
    codec: PostureCodec,
    memory: AssociativeMemory,
    *,
    seed: int,
    step_deg: float,
    max_frames: int,
    path: str = "joint",
    latent_range: float = 1.0,
    first: np.ndarray | None = None,
    sinks: Sequence[Sink] = (),
    render_workers: int = 0,
    backend: str = DEFAULT_BODY,
    keep_keys: bool = False,
    goals: np.ndarray | None = None,
    flip: bool = False,
    cover: int = 0,
) -> Phase1Record:
    """Phase 1 at the mirror (Algorithm 1): fill ``memory`` with up to its capacity of pairs.

    ``body`` sees itself (its camera should mirror); babbling is drawn from
    ``seed``; at most ``max_frames`` frames are seen. With ``render_workers``
    > 0, that many processes render (each with its own ``backend`` body)
    while this one encodes: the same frames bit for bit, sooner (see
    :mod:`mirror_imitation.experiment.overlap`). ``keep_keys`` keeps every
    frame's key in the record (self-calibration reads them); ``goals`` are
    the postures to babble towards, ``cover`` how many candidates each goal
    is chosen from (see :func:`babbling_postures`); ``flip``
    adds each frame's flipped twin (see :func:`observe`).
    """
    rng = np.random.default_rng(seed)
    stream = babbling_postures(body, codec, rng, step_deg, first, path, latent_range, goals, cover)
    frames = observe_in(
        body, encoder, codec, stream, limit=max_frames, render_workers=render_workers, backend=backend, flip=flip
    )
    return record_frames(frames, memory, sinks, keep_keys)
