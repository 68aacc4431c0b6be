"""Phase 1 of the paper (Algorithm 1): learning at the mirror, one frame at a time.

The robot babbles (towards goals its :class:`~mirror_imitation.experiment.goals.BabblingPolicy`
chooses) and, at every frame of the movement, sees itself in the mirror (key k = F(image))
and feels its posture (value v = H(posture)); the pair is stored when the
memory's answer A(k) is more than eps from v, until the memory holds t pairs.

The decision is one per-frame step, :class:`Phase1Step`, shared by every
mode: :func:`run_phase1` feeds it frames observed in the simulator (with
chunked encoding, :func:`observe`, which gives bit for bit the frames of
encoding one by one), :func:`replay` feeds it recorded frames, and the live
mode feeds it from its agents. Each step emits a :class:`Phase1Event` to
sinks: a progress bar, the :class:`Phase1Recorder`, later a dashboard. The
step checks each key (:func:`~mirror_imitation.experiment.badkeys.key_fault`):
a key that is not finite is never offered to the memory, and the recorder
counts the stream's bad keys for ``metrics.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.badkeys import NON_FINITE, Fault, KeyTally, counts_json, key_fault, memory_parts
from mirror_imitation.experiment.frames import Frame, encode_frames
from mirror_imitation.experiment.goals import BabblingPolicy, babble
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import DEFAULT_BODY, Body

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import RenderWorkersOrCount

ENCODE_CHUNK = 8
"""Frames rendered before they are encoded together (does not change any result)."""


@dataclass(frozen=True)
class Phase1Event:
    """What one step decided: the frame, whether its pair was ``kept``, the pairs now stored, and what was
    wrong with its key (``fault``: ``"non_finite"``, never offered, or ``"constant"``; ``None``: nothing)."""

    frame: Frame
    kept: bool
    pairs: int
    full: bool
    fault: Fault | None = None


Sink = Callable[[Phase1Event], None]
"""Receives every :class:`Phase1Event` (progress bars, recorders, dashboards)."""


class Phase1Step:
    """Algorithm 1's step: offer a frame's (key, value) to the memory, record the decision, tell the sinks.

    A frame whose key is not finite is not offered (its pair is not kept); the memory holds finite keys only.
    """

    def __init__(self, memory: AssociativeMemory, sinks: Sequence[Sink] = ()) -> None:
        self.memory = memory
        self.sinks = list(sinks)
        self.parts = memory_parts(memory)

    @property
    def done(self) -> bool:
        """Whether the memory holds its t pairs."""
        return self.memory.full

    def __call__(self, frame: Frame) -> Phase1Event:
        """Decide one frame; an error if the memory is already full."""
        if self.memory.full:
            raise RuntimeError(f"phase 1 is done: the memory holds its {self.memory.capacity} pairs")
        fault = key_fault(frame.key, self.parts)
        kept = fault != NON_FINITE and self.memory.offer(frame.key, frame.value)
        event = Phase1Event(frame, kept, len(self.memory), self.memory.full, fault)
        for sink in self.sinks:
            sink(event)
        return event


@dataclass
class Phase1Record:
    """What happened at the mirror: every frame's posture and value, which pairs were kept,
    (when asked for, e.g. to calibrate) every frame's key, behind a focus every frame's
    keep fraction (``focus_keep``), and the stream's bad keys (``bad_keys``, the counts of
    :meth:`~mirror_imitation.experiment.badkeys.BadKeys.counts`; ``None``: not known)."""

    postures: np.ndarray
    values: np.ndarray
    kept: np.ndarray
    cap_hit: bool
    seconds: float
    keys: np.ndarray | None = None
    focus_keep: np.ndarray | None = None
    bad_keys: dict[str, int] | None = None

    def save(self, path: str | Path, **extra: np.ndarray) -> None:
        """Write the record (and ``extra`` arrays) to an ``.npz`` file atomically."""
        info = np.array([self.cap_hit, self.seconds])
        if self.keys is not None:
            extra = {**extra, "keys": self.keys}
        if self.focus_keep is not None:
            extra = {**extra, "focus_keep": self.focus_keep}
        if self.bad_keys is not None:
            extra = {**extra, "bad_keys": counts_json(self.bad_keys)}
        fileio.write_npz(path, postures=self.postures, values=self.values, kept=self.kept, info=info, **extra)


@dataclass
class Phase1Recorder:
    """A sink that keeps every frame's posture, value and decision (and, if asked, its key), and counts
    the stream's bad keys."""

    keep_keys: bool = False
    postures: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    kept: list[bool] = field(default_factory=list)
    keys: list[np.ndarray] = field(default_factory=list)
    focus_keep: list[float] = field(default_factory=list)
    tally: KeyTally = field(default_factory=KeyTally)

    def __call__(self, event: Phase1Event) -> None:
        self.postures.append(event.frame.posture)
        self.values.append(event.frame.value)
        self.kept.append(event.kept)
        if self.keep_keys:
            self.keys.append(event.frame.key)
        if event.frame.keep is not None:
            self.focus_keep.append(event.frame.keep)
        self.tally.add(event.frame.key, event.fault)

    def record(self, cap_hit: bool, seconds: float) -> Phase1Record:
        """The frames seen so far as a :class:`Phase1Record`."""
        if not self.postures:
            raise RuntimeError("phase 1 saw no frame")
        keys = np.stack(self.keys) if self.keep_keys else None
        keep = np.array(self.focus_keep) if self.focus_keep else None
        return Phase1Record(
            np.stack(self.postures),
            np.stack(self.values),
            np.array(self.kept),
            cap_hit,
            seconds,
            keys,
            keep,
            self.tally.counts(),
        )


def observe(
    body: Body,
    encoder: ImageEncoder,
    codec: PostureCodec,
    postures: Iterable[np.ndarray],
    *,
    limit: int,
    chunk: int = ENCODE_CHUNK,
    flip: bool = False,
    masks: bool = False,
) -> Iterator[Frame]:
    """Frames of a posture stream that moves ``body``: render each posture, encode images in chunks.

    At most ``limit`` frames. Rendering ``chunk`` frames before encoding them
    together gives the same keys as encoding each alone (the encoders are
    batch-independent), so the frames do not depend on ``chunk``. With
    ``flip`` every rendered frame is followed by its flipped twin (see
    :func:`~mirror_imitation.experiment.frames.encode_frames`). With ``masks``
    each frame is rendered with the renderer's robot mask, which the encoder's
    focus reads (the ``oracle`` focus).
    """
    stream = iter(postures)
    index = 0
    per_image = 2 if flip else 1
    while index < limit:
        batch, images, found = [], [], []
        want = min(chunk, -(-(limit - index) // per_image))
        for posture in stream:
            batch.append(posture)
            if masks:
                image, mask = body.render_with_mask()
                found.append(mask)
            else:
                image = body.render()
            images.append(image)
            if len(batch) == want:
                break
        if not batch:
            return
        stacked = np.stack(found) if masks else None
        for frame in encode_frames(index, batch, np.stack(images), encoder, codec, flip, stacked):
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
    render_workers: RenderWorkersOrCount = 0,
    backend: str = DEFAULT_BODY,
    flip: bool = False,
    masks: bool = False,
) -> Iterator[Frame]:
    """The frames of :func:`observe`, rendered here or (``render_workers`` > 0) by that many ``backend`` processes.

    Frames that need the renderer's masks (``masks``) are rendered here.
    """
    if not render_workers or masks:
        return observe(body, encoder, codec, postures, limit=limit, flip=flip, masks=masks)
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
    policy: BabblingPolicy,
    max_frames: int,
    sinks: Sequence[Sink] = (),
    render_workers: RenderWorkersOrCount = 0,
    backend: str = DEFAULT_BODY,
    keep_keys: bool = False,
    flip: bool = False,
    masks: bool = False,
) -> Phase1Record:
    """Phase 1 at the mirror (Algorithm 1): fill ``memory`` with up to its capacity of pairs.

    ``body`` sees itself (its camera should mirror) and babbles as ``policy``
    says (see :mod:`~mirror_imitation.experiment.goals`); at most
    ``max_frames`` frames are seen. With ``render_workers`` > 0, that many
    processes render (each with its own ``backend`` body) while this one
    encodes: the same frames bit for bit, sooner (see
    :mod:`mirror_imitation.experiment.overlap`). ``keep_keys`` keeps every
    frame's key in the record (self-calibration reads them); ``flip`` adds
    each frame's flipped twin and ``masks`` renders each frame's robot mask
    for the encoder's focus (see :func:`observe`; it renders here, never in workers).
    """
    stream = babble(body, policy)
    frames = observe_in(
        body,
        encoder,
        codec,
        stream,
        limit=max_frames,
        render_workers=render_workers,
        backend=backend,
        flip=flip,
        masks=masks,
    )
    return record_frames(frames, memory, sinks, keep_keys)
