"""The eyes of the live run: the cameras' frames and their encoding, one at a time or in batches.

- :class:`CameraAgent` takes a picture of a body and writes the frame with the
  posture and the time at which it was taken; with a ``window`` of N it keeps
  its last N - 1 frames in a bounded deque, and each frame it writes carries
  them (``CameraFrame.earlier``, each without a history of its own, so memory
  stays bounded; their images are still rendered on first use);
- :class:`PerceptionAgent` encodes the newest frame whenever it is free and
  writes ``percept``. With ``batch`` N > 1 it encodes, in one ``encode`` call,
  the newest frame and up to N - 1 of the frames before it that it has not
  seen yet (oldest first), instead of dropping them; the frames neither
  encoded nor batched are dropped, as in the paper.

A batched step lasts ``BatchCost(n)`` simulated seconds (see
:class:`~mirror_imitation.apps.live.clock.BatchCost`); with N = 1 a camera
carries no earlier frames and perception does exactly what it did before
batching existed.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent, BatchCost
from mirror_imitation.apps.live.messages import BodyState, CameraFrame, Percept, Picture
from mirror_imitation.apps.live.topics import PERCEPT
from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.fitted import FittedFocus
from mirror_imitation.perception.focus import parse_focus, reference_of
from mirror_imitation.perception.focused import FocusedEncoder
from mirror_imitation.perception.running import RunningEncoder, RunningFocus

FP32_BATCH_MARGINAL = 0.71
"""What each image after the first adds to a batched fp32 ONNX encoding, as a fraction of one image alone.

From the bench on a quiet machine (docs/speed.md): the fp32 ViT took 90.4 ms
an image at batch 1 and 67.1 at batch 8, so 8 images cost 536.8 ms = 90.4 * (1 + 0.705 * 7)."""


def batch_cost(encoder: ImageEncoder, one_s: float) -> BatchCost:
    """The simulated seconds of ``n`` images encoded by ``encoder`` in one call, one costing ``one_s``.

    Each further image adds :data:`FP32_BATCH_MARGINAL` of ``one_s`` when the
    encoder runs several images per call (an ONNX graph, ``batch_size`` > 1), and
    as much again otherwise: the int8 ViT runs one image per call
    (``batch_size`` 1, see :mod:`mirror_imitation.perception.quantized`) and
    ``pixels`` has no runtime, so batching makes neither cheaper.
    """
    batched = not encoder.name.startswith("pixels") and getattr(encoder, "batch_size", 1) > 1
    return BatchCost(one_s, FP32_BATCH_MARGINAL if batched else 1.0)


class CameraAgent(Agent):
    """Takes a picture of a body in its latest posture (``render(posture)``) and writes it under ``frame_name``.

    ``eager`` renders at once (the wall clock: the camera's real cost is
    paid by the camera); otherwise on first use. Each frame written carries,
    as ``earlier``, the camera's ``window - 1`` frames before it (a bounded
    deque; 1: none), which the perception agent may batch.
    """

    def __init__(
        self,
        name: str,
        render: Callable[[np.ndarray], np.ndarray],
        posture_name: str,
        frame_name: str,
        *,
        period: float,
        cost: float,
        phases: frozenset[int],
        eager: bool,
        window: int = 1,
    ) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"a camera's window is a whole number of frames >= 1, got {window!r}")
        self.name = name
        self.render = render
        self.posture_name = posture_name
        self.frame_name = frame_name
        self.reads, self.writes = frozenset({posture_name}), frozenset({frame_name})
        self.period, self.cost, self.phases, self.eager = period, cost, phases, eager
        self.index = 0
        self.recent: deque[CameraFrame] = deque(maxlen=window - 1)

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """One picture of the body as it is now, with the camera's recent frames before it."""
        state: BodyState | None = board.value(self.posture_name)
        posture = REST_POSTURE if state is None else state.posture
        goal_seq = 0 if state is None else state.goal_seq
        still = state is not None and not state.moving
        picture = Picture(self.render, posture)
        bare = CameraFrame(self.frame_name, self.index, now, posture, goal_seq, picture, still=still)
        self.index += 1
        if self.eager:
            bare.image  # noqa: B018 - render now, in the camera's own time
        frame = replace(bare, earlier=tuple(self.recent)) if self.recent else bare
        self.recent.append(bare)
        return {self.frame_name: frame}


class PerceptionAgent(Agent):
    """Encodes the newest frame of the phase's camera whenever it is free; the frames it missed are dropped.

    With ``batch`` N > 1 it encodes, in one ``encode`` call, the newest frame
    and up to N - 1 of the frames before it that the camera keeps reachable
    (``CameraFrame.earlier``) and that it has not seen yet, oldest first; the
    percept written is the newest, with the older ones as its ``earlier``.
    Only frames neither encoded nor batched count as :attr:`dropped`. A step
    lasts ``cost(n)`` simulated seconds for a batch of n (:meth:`step_cost`).

    With a ``focus`` other than ``none`` each camera's frames are encoded behind the focus
    ``fitted`` gives for that camera, fitted from a warm-up exactly as the batch run fits it
    (so the same image gives the same key in both paths); a camera it gives none for (a person
    on a webcam, a video) is encoded behind a
    :class:`~mirror_imitation.perception.running.RunningFocus` (a ring-buffer median of its
    recent frames); ``align`` aligns the later cameras to phase 1's. ``fitted`` is asked again at
    every frame, so a camera whose scene changed (the dashboard) gets its new fit.
    """

    name = "perception"
    writes = frozenset({PERCEPT})

    def __init__(
        self,
        encoder: ImageEncoder,
        sources: Mapping[int, str],
        cost: BatchCost | float,
        focus: str = "none",
        batch: int = 1,
        fitted: Callable[[str], FittedFocus | None] | None = None,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ValueError(f"a perception batch is a whole number of frames >= 1, got {batch!r}")
        self.encoder = encoder
        self.focus = focus
        if parse_focus(focus).needs_masks:
            raise ValueError(f"the focus {focus!r} needs the renderer's masks, which live frames do not carry")
        self.running: dict[str, RunningEncoder] = {}
        self.fitted = fitted
        self.fixed: dict[str, tuple[FittedFocus, ImageEncoder]] = {}
        self.sources = dict(sources)
        self.reads = frozenset(self.sources.values())
        self.batch_cost = cost if isinstance(cost, BatchCost) else BatchCost(float(cost))
        self.cost = self.batch_cost.first_s
        self.batch = batch
        self.phases = frozenset(self.sources)
        self.last_index: dict[str, int] = {}
        self.dropped = 0
        self.encoded = 0
        self.batched = 1

    def trigger_for(self, phase: int) -> str | None:
        """The frames of the phase's camera."""
        return self.sources[phase]

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Encode the newest frame, with the unseen frames before it up to the batch size."""
        if trigger is None:
            raise RuntimeError(f"{self.name} steps only on a new frame (its trigger); it was stepped without one")
        frame: CameraFrame = trigger.value
        last = self.last_index.get(frame.source, -1)
        fresh = [f for f in frame.earlier if f.index > last]
        unseen = fresh[max(0, len(fresh) - (self.batch - 1)) :]
        frames = [*unseen, frame]
        images = frame.image[None] if not unseen else np.stack([f.image for f in frames])
        keys = self.encoder_for(frame.source).encode(images)
        percepts = []
        for f, key in zip(frames, keys, strict=True):
            percepts.append(Percept(key, f, f.index - last - 1))
            last = f.index
        self.last_index[frame.source] = frame.index
        self.dropped += sum(p.dropped for p in percepts)
        self.encoded += len(frames)
        self.batched = len(frames)
        return {PERCEPT: replace(percepts[-1], earlier=tuple(percepts[:-1]))}

    def step_cost(self) -> float:
        """The simulated seconds of the last step: the cost of the batch it encoded."""
        return self.batch_cost(self.batched)

    def encoder_for(self, source: str) -> ImageEncoder:
        """The encoder of one camera's frames: the bare encoder, or behind that camera's fitted (or running) focus."""
        if self.focus == "none":
            return self.encoder
        fitted = self.fitted(source) if self.fitted is not None else None
        if fitted is not None:
            if source not in self.fixed or self.fixed[source][0] is not fitted:
                self.fixed[source] = (fitted, FocusedEncoder(self.encoder, fitted))
            return self.fixed[source][1]
        if source not in self.running:
            first = self.sources.get(min(self.sources))

            def reference() -> np.ndarray | None:
                if first in self.fixed:
                    return reference_of(self.fixed[first][0])
                mirror = self.running.get(first) if first is not None else None
                return None if mirror is None else mirror.focus.median_image

            focus = RunningFocus(self.focus, reference=None if source == first else reference)
            self.running[source] = RunningEncoder(self.encoder, focus)
        return self.running[source]
