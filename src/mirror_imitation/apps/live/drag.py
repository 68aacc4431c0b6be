"""The dashboard's user, scripted: drag one joint of the twin through values and watch the imitator follow.

:class:`DragUser` is an agent of a live session that sends the page's own command
(:meth:`~mirror_imitation.apps.live.server.Dashboard.command`, ``joints``) at set clock times: the twin
at rest for the first ``each_s`` seconds, then at rest with the dragged joint at each value for
``each_s`` seconds, and samples the twin's joint and the imitator's matching joint (the other arm's,
with the mirror) at the end of each. :func:`drag` runs a session with it and fits the slope and r of
the imitator's joint against the twin's: how far the imitator follows a joint a user drags
(docs/live.md; the goal of issue 29 for the right elbow dragged 20 -> 100 degrees).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.topics import LEARNER, TWIN
from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE

if TYPE_CHECKING:
    from mirror_imitation.apps.live.server import Dashboard
    from mirror_imitation.apps.live.session import LiveSession

SAMPLE_BEFORE_S = 0.2
"""The sample of a value is taken in the last this many seconds of its hold."""


def matching_joint(joint: str, mirror: bool) -> str:
    """The imitator's joint that imitates the twin's ``joint``: the other arm's with the mirror."""
    if not mirror:
        return joint
    return ("l_" if joint.startswith("r_") else "r_") + joint[2:]


class DragUser(Agent):
    """Sets the twin at rest, then its ``joint`` to each of ``values`` for ``each_s`` clock seconds (the other
    joints at rest), as the page's slider does, and samples the twin's joint and the imitator's ``follower``."""

    name = "scripted-user"
    period = 0.05
    phases = frozenset({2})
    reads = frozenset({LEARNER.posture, TWIN.posture})

    def __init__(self, dashboard: Dashboard, joint: str, values: Sequence[float], each_s: float, follower: str) -> None:
        if joint not in JOINT_NAMES or follower not in JOINT_NAMES:
            raise ValueError(f"a dragged joint and its follower are of {', '.join(JOINT_NAMES)}: {joint}, {follower}")
        if each_s <= SAMPLE_BEFORE_S:
            raise ValueError(f"each value is held longer than {SAMPLE_BEFORE_S} s, got {each_s}")
        self.dashboard, self.joint, self.values, self.each_s = dashboard, joint, list(values), float(each_s)
        self.follower = follower
        self.sent = -2
        self.samples: dict[int, tuple[float, float]] = {}

    @property
    def duration_s(self) -> float:
        """The clock seconds the script needs: the rest, then each value."""
        return self.each_s * (len(self.values) + 1) + 0.5

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Send the command due now (once), and sample at the end of each value's hold."""
        k = int(now // self.each_s) - 1  # the first each_s seconds at rest
        if k != self.sent and k < len(self.values):
            self.sent = k
            degrees = dict(zip(JOINT_NAMES, REST_POSTURE.tolist(), strict=True))
            if k >= 0:
                degrees[self.joint] = float(self.values[k])
            self.dashboard.command(json.dumps({"cmd": "joints", "degrees": degrees}).encode())
        if 0 <= k < len(self.values) and now % self.each_s > self.each_s - SAMPLE_BEFORE_S:
            twin, imitator = board.value(TWIN.posture), board.value(LEARNER.posture)
            if twin is not None and imitator is not None:
                self.samples[k] = (
                    float(twin.posture[JOINT_NAMES.index(self.joint)]),
                    float(imitator.posture[JOINT_NAMES.index(self.follower)]),
                )
        return None


@dataclass(frozen=True)
class Followed:
    """What a drag measured: the twin's joint and the imitator's at the end of each value, the slope and r, and
    the first line of the dashboard's why-panel at the end (what answered the last twin frame)."""

    twin: list[float]
    imitator: list[float]
    slope: float
    r: float | None
    why: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data."""
        return {
            "twin": [round(v, 2) for v in self.twin],
            "imitator": [round(v, 2) for v in self.imitator],
            "slope": round(self.slope, 3),
            "r": None if self.r is None else round(self.r, 3),
            "why": self.why,
        }


def drag(session: LiveSession, joint: str, values: Sequence[float], each_s: float) -> Followed:
    """Run ``session`` (made with ``display=True`` and a saved memory, so it starts in phase 2) with a
    :class:`DragUser` dragging ``joint`` through ``values``; the imitator's matching joint against the twin's.

    Raises:
        ValueError: the session stopped before every value was sampled.
    """
    from mirror_imitation.apps.live.server import Dashboard
    from mirror_imitation.experiment.tracking import line_fit

    follower = matching_joint(joint, session.pipe.config.phase1.mirror)
    dashboard = Dashboard(session)
    user = DragUser(dashboard, joint, values, each_s, follower)
    if session.live.duration < user.duration_s:
        raise ValueError(
            f"dragging {joint} through {len(user.values)} values of {each_s} s needs a live --duration of at least "
            f"{user.duration_s:.1f} s, got {session.live.duration}"
        )
    session.add_agent(user)
    session.run()
    if sorted(user.samples) != list(range(len(user.values))):
        raise ValueError(
            f"the live run stopped after {len(user.samples)} of {len(user.values)} values were sampled "
            f"(status {session.status}); give it a --duration of at least {user.duration_s:.1f} s"
        )
    twin = [user.samples[k][0] for k in range(len(user.values))]
    imitator = [user.samples[k][1] for k in range(len(user.values))]
    slope, r = line_fit(np.array(twin), np.array(imitator))
    why = dashboard.why()
    return Followed(twin, imitator, slope, r, None if why is None or not why[1] else str(why[1][0]["label"]))
