"""How well the imitator follows one joint at a time: a sweep of postures and a line fitted per joint.

:func:`sweep` makes the postures: from the rest posture, each of the 8
moving joints (:data:`~mirror_imitation.core.joints.MOVING_DOF`) alone goes
over its range (:data:`~mirror_imitation.core.joints.PAPER_RANGES_DEG`) in
``steps`` evenly spaced values, the others staying at rest. The twin shows
them; :func:`tracking` then regresses, for each swept joint, the imitator's
*matching* joint on the twin's: with a mirror the twin's right elbow is
imitated by the imitator's left elbow (:func:`matching_joint`, as
:func:`~mirror_imitation.core.joints.mirror_posture` swaps the arms). A
perfect follower has slope 1 and Pearson r 1; one that never moves, slope 0
and no r (its answers have no spread).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, N_DOF, PAPER_RANGES_DEG, REST_POSTURE, as_postures

MIN_STEPS = 2
"""The fewest values a joint is swept over (a line needs two)."""
MAX_STEPS = 200
"""The most values a joint is swept over (8 joints x 200 postures is already a long twin run)."""


@dataclass(frozen=True)
class Sweep:
    """The swept postures (N, 10), in joint order; ``joint[i]`` is the joint that posture i moves."""

    postures: np.ndarray
    joint: np.ndarray
    steps: int

    def values(self, j: int) -> np.ndarray:
        """The values joint ``j`` was swept over (degrees)."""
        return self.postures[self.joint == j, j]


def check_steps(steps: object) -> int:
    """``steps`` as a whole number in [:data:`MIN_STEPS`, :data:`MAX_STEPS`]; a ValueError otherwise."""
    if isinstance(steps, bool) or not isinstance(steps, int) or not MIN_STEPS <= steps <= MAX_STEPS:
        raise ValueError(
            f"steps (--steps) must be a whole number from {MIN_STEPS} to {MAX_STEPS} (values each joint is swept "
            f"over), got {steps!r}"
        )
    return steps


def sweep(steps: int = 9, joints: np.ndarray = MOVING_DOF) -> Sweep:
    """From the rest posture, each of ``joints`` alone over its paper range in ``steps`` values (both ends in)."""
    steps = check_steps(steps)
    rows, moved = [], []
    for j in np.asarray(joints, dtype=int):
        lo, hi = PAPER_RANGES_DEG[j]
        for value in np.linspace(lo, hi, steps):
            posture = np.array(REST_POSTURE, dtype=np.float64)
            posture[j] = value
            rows.append(posture)
            moved.append(int(j))
    return Sweep(as_postures(np.stack(rows)), np.array(moved, dtype=int), steps)


def matching_joint(j: int, mirror: bool) -> int:
    """The imitator's joint that imitates the twin's joint ``j``: the other arm's with a mirror."""
    if not 0 <= j < N_DOF:
        raise ValueError(f"a joint index is 0..{N_DOF - 1}, got {j}")
    half = N_DOF // 2
    return (j + half) % N_DOF if mirror else j


def line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float | None]:
    """The least-squares slope of ``y`` on ``x`` and their Pearson r (None when ``y`` or ``x`` has no spread)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
        raise ValueError(f"a line needs two 1-D series of the same length >= 2, got {x.shape} and {y.shape}")
    dx, dy = x - x.mean(), y - y.mean()
    sxx, syy = float(dx @ dx), float(dy @ dy)
    if sxx == 0.0:
        raise ValueError("the swept values have no spread: a slope needs at least two different values")
    slope = float(dx @ dy) / sxx
    # A constant answer, or one that moves by float noise only, has no correlation to speak of.
    r = None if syy <= 1e-18 * max(1.0, float(y @ y)) else float(dx @ dy) / math.sqrt(sxx * syy)
    return slope, r


def tracking(swept: Sweep, taken: np.ndarray, mirror: bool) -> dict[str, dict[str, object]]:
    """Per swept joint (by the twin's joint name): the imitator's matching joint, its slope and r, the values.

    Args:
        swept: the sweep the twin showed, in order.
        taken: (N, 10) what the imitator took for each swept posture (degrees).
        mirror: phase 1 saw a mirror (the matching joint is the other arm's).
    """
    taken = as_postures(taken, clamp=False)
    if len(taken) != len(swept.postures):
        raise ValueError(f"{len(swept.postures)} postures were swept but {len(taken)} answers were given")
    out: dict[str, dict[str, object]] = {}
    for j in dict.fromkeys(swept.joint.tolist()):
        rows = swept.joint == j
        k = matching_joint(j, mirror)
        x, y = swept.postures[rows, j], taken[rows, k]
        slope, r = line_fit(x, y)
        out[JOINT_NAMES[j]] = {
            "imitator_joint": JOINT_NAMES[k],
            "slope": round(slope, 4),
            "r": None if r is None else round(r, 4),
            "swept_deg": [round(float(v), 4) for v in x],
            "answers_deg": [round(float(v), 4) for v in y],
        }
    return out


def table(paths: dict[str, dict[str, dict[str, object]]]) -> str:
    """A Markdown table: one row per swept joint, slope and r of each path (``{"batch": ..., "live": ...}``)."""
    names = list(paths)
    head = "| twin joint | imitator joint | " + " | ".join(f"{p} slope | {p} r" for p in names) + " |"
    rule = "|---|---|" + "---|---|" * len(names)
    lines = [head, rule]
    joints = list(next(iter(paths.values()))) if paths else []
    for joint in joints:
        cells = []
        for p in names:
            row = paths[p][joint]
            r = row["r"]
            cells += [f"{row['slope']:.2f}", "-" if r is None else f"{r:.2f}"]
        first = paths[names[0]][joint]["imitator_joint"]
        lines.append(f"| {joint} | {first} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
