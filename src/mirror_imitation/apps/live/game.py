"""The imitation game of the authors' earlier work: a person imitates the robot in phase 1.

The robot shows a posture p = G(z) (z uniform in [-r, r]^2, drawn from the
babbling seed); the person in front of the camera imitates it; once the
person has held still (the mean absolute difference of consecutive
perceived frames stays below ``threshold`` for ``frames`` frames), the pair
(F(image), H(p)) is offered to the memory through the shared
:class:`~mirror_imitation.experiment.phase1.Phase1Step` and the robot shows
the next posture. A movement of the person re-arms the game, so each still
spell gives one pair. Phase 2 is the same as with a video: the robot
imitates the person.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.messages import Goal, Percept
from mirror_imitation.apps.live.topics import LEARNER, PAIRS, PERCEPT, PHASE, PHASE1_EVENT, TWIN_FRAME
from mirror_imitation.core.joints import as_posture
from mirror_imitation.experiment.phase1 import Frame, Phase1Step
from mirror_imitation.posture.codec import PostureCodec


class GameAgent(Agent):
    """Phase 1 of the imitation game: shows postures and stores a pair when the person held still."""

    name = "game"
    phases = frozenset({1})
    reads = frozenset({PERCEPT})
    writes = frozenset({LEARNER.goal, PAIRS, PHASE1_EVENT, PHASE})

    def __init__(
        self,
        step: Phase1Step,
        codec: PostureCodec,
        rng: np.random.Generator,
        *,
        latent_range: float,
        threshold: float,
        frames: int,
        cost: float,
    ) -> None:
        self.phase1, self.codec, self.rng = step, codec, rng
        self.latent_range, self.threshold, self.still_frames = latent_range, threshold, frames
        self.cost = cost
        self.shown: np.ndarray | None = None
        self.last: np.ndarray | None = None
        self.still = 0
        self.armed = True
        self.offered = 0
        self.differences: list[float] = []

    def trigger_for(self, phase: int) -> str | None:
        """Every percept of the person."""
        return PERCEPT

    def _next(self) -> Goal:
        z = self.rng.uniform(-self.latent_range, self.latent_range, 2)
        self.shown = as_posture(self.codec.decode(z))
        return Goal.to(self.shown, latent=z)

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Watch the person; store a pair at the end of each still spell."""
        assert trigger is not None
        percept: Percept = trigger.value
        if percept.frame.source != TWIN_FRAME or self.phase1.done:
            return None
        out: dict[str, Any] = {}
        if self.shown is None:
            out[LEARNER.goal] = self._next()
        image = percept.frame.image.astype(np.int16)
        difference = np.inf if self.last is None else float(np.abs(image - self.last).mean())
        self.last = image
        self.differences.append(difference)
        if difference > self.threshold:
            self.still, self.armed = 0, True
            return out
        self.still += 1
        if not (self.armed and self.still >= self.still_frames):
            return out
        assert self.shown is not None
        value = self.codec.encode(self.shown)
        event = self.phase1(Frame(self.offered, self.shown, value, percept.key))
        self.offered += 1
        self.armed = False
        out[PAIRS] = event.pairs
        out[PHASE1_EVENT] = {"value": value.tolist(), "kept": event.kept, "pairs": event.pairs}
        if event.full:
            out[PHASE] = 2
        else:
            out[LEARNER.goal] = self._next()
        return out
