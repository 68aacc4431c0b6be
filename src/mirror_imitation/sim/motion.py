"""Smooth movement as pure interpolation: the postures a body passes through on its way to a goal.

Movement is not a backend's business: a body only takes postures. These
functions say which postures a movement passes, so every backend (and the
live mode, which moves at a joint speed) moves the same way.
"""

from __future__ import annotations

import math

import numpy as np

from mirror_imitation.core.joints import as_posture, as_postures

MAX_STEP_DEG = 360.0
"""The largest joint step a movement may take per frame (degrees)."""


def check_step(step_deg: object) -> float:
    """``step_deg`` as a float in (0, 360]; the error says what to give."""
    if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float, np.integer, np.floating)):
        raise ValueError(f"step_deg (the joint step per frame, degrees) must be a number, got {step_deg!r}")
    step = float(step_deg)
    if not (math.isfinite(step) and 0.0 < step <= MAX_STEP_DEG):
        raise ValueError(
            f"step_deg (the joint step per frame) must be in (0, {MAX_STEP_DEG:g}] degrees, got {step_deg!r}"
        )
    return step


def joint_path(start: object, goal: object, step_deg: float) -> np.ndarray:
    """The postures of a straight move in joint space from ``start`` to ``goal``, without ``start``.

    The line is cut into equal steps so that no joint moves more than
    ``step_deg`` degrees a step; the last posture is the (clamped) goal.
    Empty (0, 10) if the body is already at the goal.
    """
    step = check_step(step_deg)
    a, b = as_posture(start), as_posture(goal)
    steps = int(np.ceil(np.max(np.abs(b - a)) / step - 1e-9))
    if steps <= 0:
        return np.zeros((0, a.shape[0]))
    return as_postures(np.stack([a + (b - a) * (i / steps) for i in range(1, steps + 1)]))


def steps_at_speed(start: object, goal: object, speed_deg_s: float, dt_s: float) -> np.ndarray:
    """The postures of a move at ``speed_deg_s`` (fastest joint) sampled every ``dt_s`` seconds."""
    if not (math.isfinite(speed_deg_s) and speed_deg_s > 0 and math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"speed and time step must be positive, got {speed_deg_s} deg/s and {dt_s} s")
    return joint_path(start, goal, min(speed_deg_s * dt_s, MAX_STEP_DEG))
