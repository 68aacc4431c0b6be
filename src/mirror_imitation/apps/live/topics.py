"""The blackboard's topics: one table of every name a live agent may read or write, and the wiring check.

Every :class:`~mirror_imitation.apps.live.clock.Agent` declares the topics it
``reads`` and ``writes``; :func:`check_wiring` (run when a runner is built)
refuses a topic that is not in :data:`TOPICS`, a trigger the agent does not
declare, and a topic that some agent reads but nobody writes, with a line
that names the topic and the agent. The runners also refuse, at run time,
a value written under an undeclared topic and a read of an undeclared one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class BodyTopics:
    """The three topics of one body (``learner`` or ``twin``): its goal, its posture and its arrivals."""

    body: str

    @property
    def goal(self) -> str:
        """Where the body should go (a :class:`~mirror_imitation.apps.live.messages.Goal`)."""
        return f"{self.body}.goal"

    @property
    def posture(self) -> str:
        """Where the body is (a :class:`~mirror_imitation.apps.live.messages.BodyState`)."""
        return f"{self.body}.posture"

    @property
    def arrived(self) -> str:
        """The blackboard ``seq`` of the goal the body reached last (0: none yet)."""
        return f"{self.body}.arrived"

    @property
    def names(self) -> tuple[str, str, str]:
        """The goal, posture and arrival topics."""
        return self.goal, self.posture, self.arrived


LEARNER = BodyTopics("learner")
"""The robot that learns at the mirror and imitates in phase 2."""
TWIN = BodyTopics("twin")
"""The robot the imitator watches in phase 2."""

PHASE = "phase"
ERRORS = "errors"
MIRROR_FRAME = "mirror.frame"
TWIN_FRAME = "twin.frame"
IMITATOR_FRAME = "imitator.frame"
PERCEPT = "percept"
PAIRS = "pairs"
PHASE1_EVENT = "phase1.event"
PHASE1_SEEN = "phase1.seen"
ANSWER = "imitator.answer"
PHASE2_RESULT = "phase2.result"
PHASE2_ERROR = "phase2.error"
TWIN_DONE = "twin.done"
BABBLING_MOVEMENTS = "babbling.movements"
USER_TWIN = "user.twin"

TOPICS: dict[str, str] = {
    PHASE: "the current phase, 1 (mirror) or 2 (imitation)",
    ERRORS: "the agents' failures, a list of {agent, error} (written by the runner)",
    MIRROR_FRAME: "the learner's picture in the mirror (CameraFrame)",
    TWIN_FRAME: "the picture of the twin, a video or a webcam (CameraFrame)",
    IMITATOR_FRAME: "the imitator's picture for the dashboard (CameraFrame)",
    PERCEPT: "the newest encoded frame (Percept; a batch's older frames in its earlier)",
    PAIRS: "how many pairs the memory holds",
    PHASE1_EVENT: "one decided mirror frame: {value, kept, pairs} (a batch: the older ones' in earlier)",
    PHASE1_SEEN: "the seq of the learner's goal that phase 1 last perceived the arm still at (0: the start)",
    ANSWER: "the memory's answer A(key) to the newest twin percept (a posture feature vector)",
    PHASE2_RESULT: "the imitation of one shown posture: {set, index, nmae, done}",
    PHASE2_ERROR: "the imitation error now, NMAE in percent",
    TWIN_DONE: "the twin showed every posture (or the video ended)",
    BABBLING_MOVEMENTS: "how many babbling movements were started",
    USER_TWIN: "what the dashboard's user set on the twin: {held, posture, clamped, scene, applied}",
    LEARNER.goal: "where the learner should go (Goal)",
    LEARNER.posture: "where the learner is (BodyState)",
    LEARNER.arrived: "the seq of the learner's goal it reached last",
    TWIN.goal: "where the twin should go (Goal)",
    TWIN.posture: "where the twin is (BodyState)",
    TWIN.arrived: "the seq of the twin's goal it reached last",
}
"""Every topic of the live run and what its value is."""


class Declared(Protocol):
    """What the wiring check needs of an agent."""

    name: str
    phases: frozenset[int]
    reads: frozenset[str]
    writes: frozenset[str]

    def trigger_for(self, phase: int) -> str | None:
        """The topic whose newer entries start a step in ``phase``."""
        ...


def check_wiring(agents: Iterable[Declared], given: Iterable[str] = ()) -> None:
    """Refuse agents whose topics do not fit together.

    ``given`` are topics written by someone other than an agent (the runner's
    ``errors``, the session's ``phase`` when phase 2 starts from a saved memory).

    Raises:
        ValueError: an unknown topic, an undeclared trigger, or a read topic that nobody writes.
    """
    agents = list(agents)
    writers: set[str] = set(given)
    for agent in agents:
        for topic in sorted(agent.reads | agent.writes):
            if topic not in TOPICS:
                raise ValueError(f"agent {agent.name} declares the unknown topic {topic!r}; add it to TOPICS")
        for phase in sorted(agent.phases):
            trigger = agent.trigger_for(phase)
            if trigger is not None and trigger not in agent.reads:
                raise ValueError(f"agent {agent.name} is triggered by {trigger!r} but does not declare it in reads")
        writers |= agent.writes
    for agent in agents:
        missing = sorted(agent.reads - writers)
        if missing:
            raise ValueError(f"agent {agent.name} reads {missing[0]!r}, which no agent of this run writes")
