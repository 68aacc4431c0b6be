"""The agents of the live run and the values they write on the blackboard.

Phase 1 (at the mirror) and phase 2 (imitating the twin) are made of the
same kinds of agents:

- :class:`BodyAgent` moves a body towards its latest ``<body>.goal`` at a joint
  speed (deg/s, fastest joint) and writes ``<body>.posture`` and, on arrival,
  ``<body>.arrived``;
- the cameras and perception (:mod:`.frames`) take pictures and write ``percept``;
- :class:`AssociationAgent` runs phase 1's :class:`~mirror_imitation.experiment.phase1.Phase1Step`
  on each percept of the mirror (every frame of a batch, in order) and, in
  phase 2, sets the imitator's goal G(A(key)) from the newest;
- :class:`BabblingAgent` gives the learner its next babbling goal when a movement is done;
- :class:`TwinDriver` moves the twin through the test postures, holding each,
  and records what the imitator did.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.messages import BodyState, CameraFrame, Goal, Percept
from mirror_imitation.apps.live.topics import (
    ANSWER,
    BABBLING_MOVEMENTS,
    LEARNER,
    MIRROR_FRAME,
    PAIRS,
    PERCEPT,
    PHASE,
    PHASE1_EVENT,
    PHASE1_SEEN,
    PHASE2_ERROR,
    PHASE2_RESULT,
    TWIN,
    TWIN_DONE,
    USER_TWIN,
    BodyTopics,
)
from mirror_imitation.apps.live.why import thumbnail
from mirror_imitation.core.joints import REST_POSTURE, as_posture, mirror_posture, nmae_per_posture
from mirror_imitation.experiment.badkeys import finite_answers
from mirror_imitation.experiment.goals import BabblingPolicy
from mirror_imitation.experiment.phase1 import Frame, Phase1Step
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim.motion import step_at_speed


class BodyAgent(Agent):
    """Moves a body towards ``<body>.goal`` at ``speed`` deg/s (the fastest joint), one control tick a step."""

    def __init__(self, body: str, start: np.ndarray, speed: float, period: float, phases: frozenset[int]) -> None:
        self.name = f"{body}-body"
        self.topics = BodyTopics(body)
        self.reads = frozenset({self.topics.goal})
        self.writes = frozenset({self.topics.posture, self.topics.arrived})
        self.period = period
        self.cost = 0.0
        self.phases = phases
        self.speed = speed
        self.posture = as_posture(start)
        self.goal_seq = 0
        self.waypoints: list[np.ndarray] = []
        self.last: float | None = None

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Move for the time since the last tick; write the posture while moving and once on arrival."""
        dt = self.period if self.last is None else max(now - self.last, 1e-6)
        first = self.last is None
        self.last = now
        topics = self.topics
        goal = board.read(topics.goal)
        if goal is not None and goal.seq != self.goal_seq:
            self.goal_seq = goal.seq
            self.waypoints = [np.asarray(w) for w in goal.value.waypoints]
        if not self.waypoints:
            if first:
                return {topics.posture: BodyState(self.posture.copy(), 0, False), topics.arrived: 0}
            return None
        self.posture, arrived = step_at_speed(self.posture, self.waypoints[0], self.speed, dt)
        if arrived:
            self.waypoints.pop(0)
        out: dict[str, Any] = {topics.posture: BodyState(self.posture.copy(), self.goal_seq, True)}
        if not self.waypoints:
            out[topics.posture] = BodyState(self.posture.copy(), self.goal_seq, False)
            out[topics.arrived] = self.goal_seq
        return out


class AssociationAgent(Agent):
    """Phase 1: offers each mirror percept's (key, H(posture at the frame's time)); phase 2: the imitator's goal.

    Phase 1 is the shared :class:`~mirror_imitation.experiment.phase1.Phase1Step` (a key that is not
    finite is never stored); in phase 2 such a key is answered with the mean stored posture. Phase 1
    ends (``phase`` = 2) when the memory holds its pairs or after ``max_frames`` frames offered.
    With ``frame_step_deg`` > 0 a mirror frame is offered only once some joint has moved that many
    degrees since the last frame offered, or when the arm is still at a posture not offered yet
    (the end of a movement): the batch run's frames are ``step_deg`` apart and each movement ends
    with a frame at its goal, while a camera faster than the arm would offer many near-duplicate
    frames of fewer movements. The others are counted in :attr:`skipped`. Each still frame
    perceived writes its goal's seq under ``phase1.seen``, which the babbling waits for.
    A batched percept (:meth:`~.messages.Percept.batch`) offers every frame of
    its batch in time order, and its step costs ``cost`` per frame offered. In
    phase 2 only the newest percept of a batch sets the goal: the older frames
    are stale, and a goal written for each would be replaced before the body
    read it (one value per topic per step), so it is the same goal.
    It keeps a small thumbnail of each kept frame (:attr:`thumbnails`, in memory order) for the dashboard.
    ``direct`` (keys -> postures; a self-model's own joints, ``--answer direct``) answers each finite
    phase-2 key instead of the memory, as the batch run's direct answer does.
    """

    name = "association"
    reads = frozenset({PERCEPT, PHASE})
    writes = frozenset({LEARNER.goal, ANSWER, PAIRS, PHASE1_EVENT, PHASE1_SEEN, PHASE})

    def __init__(
        self,
        step: Phase1Step,
        codec: PostureCodec,
        max_frames: int,
        cost: float,
        frame_step_deg: float = 0.0,
        direct: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if not frame_step_deg >= 0:
            raise ValueError(f"the step between offered frames is >= 0 degrees, got {frame_step_deg!r}")
        self.phase1 = step
        self.direct = direct
        self.frame_step_deg = float(frame_step_deg)
        self.last_offered: np.ndarray | None = None
        self.skipped = 0
        self.last_key: np.ndarray | None = None
        """The key of the latest phase-2 answer (for the why-weights of what the imitator took)."""
        self.codec = codec
        self.max_frames = max_frames
        self.cost = cost
        self.frames = 0
        self.frames_per_goal: dict[int, int] = {}
        self.thumbnails: list[np.ndarray] = []
        self.offered = 0

    def trigger_for(self, phase: int) -> str | None:
        """Every percept."""
        return PERCEPT

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Decide one percept (in phase 1, every frame of its batch)."""
        if trigger is None:
            raise RuntimeError(f"{self.name} steps only on a new percept (its trigger); it was stepped without one")
        percept: Percept = trigger.value
        self.offered = 0
        if board.value(PHASE, 1) == 1:
            if percept.frame.source != MIRROR_FRAME or self.phase1.done:
                return None
            return self._learn(percept.batch())
        if percept.frame.source == MIRROR_FRAME:
            return None
        answer, bad = finite_answers(self.phase1.memory, percept.key)  # a key that is not finite: the mean posture
        self.last_key = np.asarray(percept.key)
        posture = self.codec.decode(answer)
        if self.direct is not None and not bool(bad):
            posture = as_posture(self.direct(np.asarray(percept.key, dtype=np.float64)[None])[0])
            answer = self.codec.encode(posture)
        goal = Goal.to(posture, latent=answer, frame_time=percept.frame.time, frame_index=percept.frame.index)
        return {LEARNER.goal: goal, ANSWER: answer}

    def step_cost(self) -> float:
        """The simulated seconds of the last step: ``cost`` for each frame it offered (at least one)."""
        return self.cost * max(1, self.offered)

    def _learn(self, batch: tuple[Percept, ...]) -> Mapping[str, Any] | None:
        events: list[dict[str, Any]] = []
        ended = False
        seen: int | None = None
        for percept in batch:
            frame = percept.frame
            self.frames_per_goal[frame.goal_seq] = self.frames_per_goal.get(frame.goal_seq, 0) + 1
            if frame.still:
                seen = frame.goal_seq
            if not self._offers(frame):
                self.skipped += 1
                continue
            self.last_offered = np.asarray(frame.posture, dtype=np.float64)
            value = self.codec.encode(frame.posture)
            event = self.phase1(Frame(self.frames, frame.posture, value, percept.key))
            self.frames += 1
            self.offered += 1
            if event.kept:
                self.thumbnails.append(thumbnail(frame.image))
            events.append({"value": value.tolist(), "kept": event.kept, "pairs": event.pairs})
            ended = event.full or self.frames >= self.max_frames
            if ended:
                break
        out: dict[str, Any] = {} if seen is None else {PHASE1_SEEN: seen}
        if events:
            out[PAIRS] = events[-1]["pairs"]
            out[PHASE1_EVENT] = {**events[-1], "earlier": events[:-1]} if len(events) > 1 else events[-1]
        if ended:
            out[PHASE] = 2
        return out or None

    def _offers(self, frame: CameraFrame) -> bool:
        """Whether ``frame`` is offered: the first, or some joint ``frame_step_deg`` from the last offered, or the
        arm still at a posture not the last offered (every frame with ``frame_step_deg`` 0)."""
        if self.last_offered is None or self.frame_step_deg <= 0:
            return True
        moved = float(np.abs(np.asarray(frame.posture, dtype=np.float64) - self.last_offered).max())
        return moved >= self.frame_step_deg or (frame.still and moved > 0)


class BabblingAgent(Agent):
    """Gives the learner its next babbling goal when its movement is done and seen (phase 1).

    A movement is done when phase 1 perceived the arm still at its goal (``phase1.seen``): the arm
    holds at each goal until the mirror frame of it was perceived, as each of the batch run's
    movements ends with a frame at its goal.

    The goals come from the run's :class:`~mirror_imitation.experiment.goals.BabblingPolicy`
    (the batch run's: latent, repertoire or cover goals, any posture model);
    the learner's body moves to each at the joint speed, or, with
    ``path="latent"``, through G of the straight latent segment (waypoints
    ``step_deg`` apart).
    """

    name = "babbling"
    phases = frozenset({1})
    reads = frozenset({PHASE1_SEEN, LEARNER.goal, LEARNER.posture})
    writes = frozenset({LEARNER.goal, BABBLING_MOVEMENTS})

    def __init__(self, policy: BabblingPolicy, *, cost: float) -> None:
        self.policy = policy
        self.cost = cost
        self.here: np.ndarray | None = None
        self.movements = 0

    def trigger_for(self, phase: int) -> str | None:
        """Phase 1's sightings of the arm still at a goal."""
        return PHASE1_SEEN

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """A new goal if the arm was seen still at the latest one."""
        if trigger is None:
            return None
        goal = board.read(LEARNER.goal)
        if goal is not None and trigger.value != goal.seq:
            return None
        state: BodyState | None = board.value(LEARNER.posture)
        at = REST_POSTURE if state is None else state.posture
        chosen = self.policy.chooser.next(at)
        posture = as_posture(chosen.posture)
        if self.policy.path == "latent" and self.here is not None:
            waypoints = self.policy.waypoints(at, self.here, chosen)
        else:
            waypoints = posture[None]
        self.here = np.asarray(chosen.latent, dtype=np.float64)
        self.movements += 1
        return {LEARNER.goal: Goal(posture, waypoints, latent=self.here), BABBLING_MOVEMENTS: self.movements}


@dataclass(frozen=True)
class Shown:
    """One posture the twin shows: its test set and index, the posture ``shown`` and the imitator's ``target``."""

    set_key: str
    index: int
    shown: np.ndarray
    target: np.ndarray


class TwinDriver(Agent):
    """Moves the twin through the test postures, holds each ``hold_s`` seconds, and records the imitation.

    At the end of each hold it keeps the imitator's posture and the memory's
    latest answer; every step it samples the twin's target and the
    imitator's posture (the imitation error over time and the lag). With
    ``user`` (a dashboard that drives the twin) it shows nothing while
    ``user.twin`` says the user holds the twin, and shows the interrupted
    posture again once the user lets go.
    """

    name = "twin-driver"
    phases = frozenset({2})
    reads = frozenset({TWIN.posture, TWIN.goal, TWIN.arrived, LEARNER.posture, ANSWER})
    writes = frozenset({PHASE2_ERROR, TWIN.goal, PHASE2_RESULT, TWIN_DONE})

    def __init__(
        self,
        shows: list[Shown],
        hold_s: float,
        period: float,
        mirror: bool,
        value_dim: int,
        user: bool = False,
        key_of_answer: Callable[[], np.ndarray | None] | None = None,
    ) -> None:
        self.shows = shows
        self.key_of_answer = key_of_answer
        self.keys: list[np.ndarray | None] = []
        self.value_dim = value_dim
        self.user = user
        if user:
            self.reads = self.reads | {USER_TWIN}
        self.hold_s, self.period, self.mirror = hold_s, period, mirror
        self.cost = 0.0
        self.i = 0
        self.hold_until: float | None = None
        self.sent = False
        self.taken: list[np.ndarray] = []
        self.answers: list[np.ndarray] = []
        self.trace: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.started: float | None = None

    @property
    def done(self) -> bool:
        """Whether every posture was shown and recorded."""
        return self.i >= len(self.shows)

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Sample the imitation, and move on to the next posture when the hold is over."""
        if self.done:
            return None
        self.started = now if self.started is None else self.started
        out: dict[str, Any] = {}
        twin: BodyState | None = board.value(TWIN.posture)
        learner: BodyState | None = board.value(LEARNER.posture)
        if twin is not None and learner is not None:
            target = mirror_posture(twin.posture) if self.mirror else twin.posture
            self.trace.append((now, target, learner.posture))
            out[PHASE2_ERROR] = float(nmae_per_posture(learner.posture, target)[0])
        if self.user and board.value(USER_TWIN, {}).get("held"):
            self.sent, self.hold_until = False, None
            return out
        show = self.shows[self.i]
        if not self.sent:
            self.sent = True
            out[TWIN.goal] = Goal.to(show.shown)
            return out
        goal = board.read(TWIN.goal)
        if self.hold_until is None:
            if goal is not None and board.value(TWIN.arrived) == goal.seq:
                self.hold_until = now + self.hold_s
            return out
        if now < self.hold_until or learner is None:
            return out
        answer = board.value(ANSWER)
        self.taken.append(learner.posture.copy())
        self.answers.append(np.full(self.value_dim, np.nan) if answer is None else np.asarray(answer))
        self.keys.append(None if self.key_of_answer is None or answer is None else self.key_of_answer())
        error = float(nmae_per_posture(learner.posture, show.target)[0])
        out[PHASE2_RESULT] = {"set": show.set_key, "index": show.index, "nmae": error, "done": self.i + 1}
        self.i += 1
        self.hold_until = None
        self.sent = False
        if self.done:
            out[TWIN_DONE] = True
        return out
