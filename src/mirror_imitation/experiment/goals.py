"""Where the robot babbles next: one babbling policy for every mode.

A :class:`GoalChooser` picks each movement's goal: G(z) for z uniform in
[-r, r]^k (``latent``, the paper's), a posture of the robot's own motor
repertoire (``postures``), or the one of ``cover`` repertoire candidates
farthest from the goals visited so far (``cover``). A :class:`BabblingPolicy`
is a chooser and a way to move (a straight line in joint space or in the
latent space, ``step_deg`` apart). The batch run, the study recordings, the
live :class:`~mirror_imitation.apps.live.agents.BabblingAgent` and the
imitation game all babble through it, so they draw the same goals from the
same seed with any posture model (any latent dimension, per arm or not).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from mirror_imitation.core.joints import N_DOF, RANGE_SPAN_DEG, as_postures, mirror_posture
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body
from mirror_imitation.sim.motion import check_step, joint_steps

GOAL_KINDS = ("latent", "postures", "cover")
"""How a :class:`GoalChooser` picks goals."""

PATHS = ("joint", "latent")
"""How a :class:`BabblingPolicy` moves towards a goal."""


@dataclass(frozen=True)
class BabblingGoal:
    """One movement's goal: the ``posture`` (10 angles, degrees) and its point in the codec's ``latent`` space."""

    posture: np.ndarray
    latent: np.ndarray


class GoalChooser:
    """Picks babbling goals from ``rng``: the same goals for the same seed, in every mode.

    Args:
        codec: the posture model (H, G); its ``latent_dim`` is the dimension of z.
        rng: the babbling's random stream.
        kind: ``latent`` (G(z), z uniform in [-latent_range, latent_range]^k), ``postures``
            (a random posture of ``repertoire``) or ``cover`` (the one of ``cover`` random
            repertoire postures farthest, per arm and range-normalised L1, from the goals so far).
        latent_range: r of ``latent`` goals.
        repertoire: postures (N, 10) in degrees for ``postures`` and ``cover``.
        cover: the candidates of each ``cover`` goal (at least 2).
        first: latent points (M, k) visited before the chosen goals (e.g. the showcase postures).
    """

    def __init__(
        self,
        codec: PostureCodec,
        rng: np.random.Generator,
        *,
        kind: str = "latent",
        latent_range: float = 1.0,
        repertoire: np.ndarray | None = None,
        cover: int = 16,
        first: np.ndarray | None = None,
    ) -> None:
        if kind not in GOAL_KINDS:
            raise ValueError(f"goal kind must be one of {', '.join(GOAL_KINDS)}, got {kind!r}")
        if kind != "latent" and (repertoire is None or len(repertoire) == 0):
            raise ValueError(f"{kind} goals need a repertoire of postures (N, 10), got none")
        if kind == "cover" and (isinstance(cover, bool) or not isinstance(cover, int) or cover < 2):
            raise ValueError(f"cover goals are chosen from at least 2 candidates, got {cover!r}")
        if not np.isfinite(latent_range) or latent_range <= 0:
            raise ValueError(f"latent_range must be a positive finite number, got {latent_range!r}")
        self.codec, self.rng, self.kind = codec, rng, kind
        self.latent_range, self.cover = float(latent_range), cover
        self.repertoire = np.empty((0, 10)) if repertoire is None else np.asarray(repertoire, dtype=np.float64)
        self.queue = [] if first is None else list(np.atleast_2d(first))
        self.visited: list[np.ndarray] = []

    def next(self, here: np.ndarray) -> BabblingGoal:
        """The next goal for a body now at posture ``here`` (the first call's ``here`` counts as visited)."""
        if not self.visited:
            self.visited.append(np.asarray(here, dtype=np.float64) / RANGE_SPAN_DEG)
        if self.queue:
            z = np.asarray(self.queue.pop(0), dtype=np.float64)
            return BabblingGoal(self.codec.decode(z), z)
        if self.kind == "latent":
            z = self.rng.uniform(-self.latent_range, self.latent_range, self.codec.latent_dim)
            return BabblingGoal(self.codec.decode(z), z)
        goals = self.repertoire
        if self.kind == "cover":
            picks = goals[self.rng.integers(len(goals), size=self.cover)]
            seen = np.stack(self.visited)
            goal = picks[int(np.argmax([_arm_gap(c / RANGE_SPAN_DEG, seen) for c in picks]))]
            self.visited.append(goal / RANGE_SPAN_DEG)
        else:
            goal = goals[int(self.rng.integers(len(goals)))]
        return BabblingGoal(goal, self.codec.encode(goal))

    def postures(self, here: np.ndarray, n: int) -> np.ndarray:
        """The postures (n, 10) of the next ``n`` goals, e.g. a warm-up spread over the repertoire."""
        return np.stack([np.asarray(self.next(here).posture, dtype=np.float64).reshape(-1) for _ in range(n)])


def _arm_gap(candidate: np.ndarray, seen: np.ndarray) -> float:
    """The two arms' distances (L1, range-normalised) to their nearest seen arm posture, summed."""
    right = np.abs(seen[:, :5] - candidate[:5]).sum(axis=1).min()
    left = np.abs(seen[:, 5:] - candidate[5:]).sum(axis=1).min()
    return float(right + left)


@dataclass
class BabblingPolicy:
    """A goal chooser and a way to move: ``path`` (``joint`` or ``latent``) with waypoints ``step_deg`` apart."""

    chooser: GoalChooser
    step_deg: float
    path: str = "joint"

    def __post_init__(self) -> None:
        if self.path not in PATHS:
            raise ValueError(f"path must be one of {', '.join(PATHS)}, got {self.path!r}")
        self.step_deg = check_step(self.step_deg)

    @property
    def codec(self) -> PostureCodec:
        """The posture model the goals come from."""
        return self.chooser.codec

    def waypoints(self, here: np.ndarray, previous: np.ndarray | None, goal: BabblingGoal) -> np.ndarray:
        """The postures of the movement from posture ``here`` to ``goal`` (``previous``: the last goal's latent).

        ``path="latent"`` decodes the straight latent segment from the previous
        goal (the first movement, from the rest pose, is always a joint-space one).
        """
        postures = list(self.moves(here, previous, goal))
        return np.stack(postures) if postures else np.zeros((0, N_DOF))

    def moves(self, here: np.ndarray, previous: np.ndarray | None, goal: BabblingGoal) -> Iterator[np.ndarray]:
        """The postures of :meth:`waypoints` one at a time: a consumer that stops early pays only for those taken."""
        if self.path == "latent" and previous is not None:
            return iter(latent_path(self.codec, previous, goal.latent, self.step_deg))
        return joint_steps(here, goal.posture, self.step_deg)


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


def babble(body: Body, policy: BabblingPolicy) -> Iterator[np.ndarray]:
    """Move ``body`` as ``policy`` babbles and yield each posture it takes, starting with the current one.

    A movement that goes nowhere (the goal is where the body is) still gives
    one frame, so the stream never stalls.
    """
    for posture, _ in babble_with_goals(body, policy):
        yield posture


def babble_with_goals(body: Body, policy: BabblingPolicy) -> Iterator[tuple[np.ndarray, BabblingGoal | None]]:
    """:func:`babble`'s postures, each with the goal of the movement it belongs to (``None`` for the start)."""
    yield body.posture, None
    previous: np.ndarray | None = None
    while True:
        goal = policy.chooser.next(body.posture)
        moved = False
        for posture in policy.moves(body.posture, previous, goal):
            moved = True
            yield body.set_posture(posture), goal
        if not moved:
            yield body.posture, goal
        previous = goal.latent


def frame_goals(body: Body, policy: BabblingPolicy, postures: np.ndarray, flip: bool = False) -> np.ndarray | None:
    """The goal (10 angles, degrees) each phase-1 frame heads for, replayed with a fresh ``policy`` on ``body``.

    Frame k's goal is that of the movement its next posture belongs to, so a
    frame that ends a movement already heads for the next goal. ``postures``
    are the frames' postures (with ``flip``, each frame followed by its mirror
    twin, whose goal is mirrored too). ``body`` starts at the first posture and
    is put back where it was. ``None`` when the replay does not give the same
    postures (the stream was not the policy's).
    """
    frames = np.asarray(postures, dtype=np.float64)
    seen = frames[0::2] if flip else frames
    start = body.posture
    body.set_posture(seen[0])
    try:
        stream = babble_with_goals(body, policy)
        items = [next(stream) for _ in range(len(seen) + 1)]
    finally:
        body.set_posture(start)
    if not np.array_equal(np.stack([posture for posture, _ in items[: len(seen)]]), seen):
        return None
    out = as_postures([np.asarray(goal.posture).reshape(-1) for _, goal in items[1:] if goal is not None])
    if flip:
        out = np.stack([out, mirror_posture(out)], axis=1).reshape(-1, N_DOF)[: len(frames)]
    return out
