"""The imitation game of the authors' earlier work: a person imitates the robot in phase 1.

The robot shows a posture p, the next goal of the run's babbling policy
(:class:`~mirror_imitation.experiment.goals.GoalChooser`, drawn from the
babbling seed: G(z), a repertoire posture or a cover goal); the person in front of the camera imitates it; once the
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
from mirror_imitation.core.joints import REST_POSTURE, as_posture
from mirror_imitation.experiment.goals import GoalChooser
from mirror_imitation.experiment.phase1 import Frame, Phase1Step


class GameAgent(Agent):
    """Phase 1 of the imitation game: shows postures and stores a pair when the person held still."""

    name = "game"
    phases = frozenset({1})
    reads = frozenset({PERCEPT})
    writes = frozenset({LEARNER.goal, PAIRS, PHASE1_EVENT, PHASE})

    def __init__(
        self,
        step: Phase1Step,
        chooser: GoalChooser,
        *,
        threshold: float,
        frames: int,
        cost: float,
    ) -> None:
        self.phase1, self.chooser, self.codec = step, chooser, chooser.codec
        self.threshold, self.still_frames = threshold, frames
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
        goal = self.chooser.next(REST_POSTURE if self.shown is None else self.shown)
        self.shown = as_posture(goal.posture)
        return Goal.to(self.shown, latent=np.asarray(goal.latent, dtype=np.float64))

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Watch the person; store a pair at the end of each still spell."""
        if trigger is None:
            return None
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
