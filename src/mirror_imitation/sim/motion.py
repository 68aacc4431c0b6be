"""Smooth movement as pure interpolation: the postures a body passes through on its way to a goal.

Movement is not a backend's business: a body only takes postures. These
functions say which postures a movement passes, so every backend (and the
live mode, which moves at a joint speed) moves the same way.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from mirror_imitation.core.joints import as_posture

MAX_STEP_DEG = 360.0
"""The largest joint step a movement may take per frame (degrees)."""

MIN_STEP_DEG = 0.01
"""The smallest joint step per frame a babbling movement may be asked for (degrees): a finer one crawls."""


def check_step(step_deg: object) -> float:
    """``step_deg`` as a float in [:data:`MIN_STEP_DEG`, :data:`MAX_STEP_DEG`]; the error says what to give."""
    if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float, np.integer, np.floating)):
        raise ValueError(f"step_deg must be a number (the joint step per frame, degrees), got {step_deg!r}")
    step = float(step_deg)
    if not (math.isfinite(step) and MIN_STEP_DEG <= step <= MAX_STEP_DEG):
        raise ValueError(
            f"step_deg must be in [{MIN_STEP_DEG:g}, {MAX_STEP_DEG:g}] degrees (the joint step per frame), "
            f"got {step_deg!r}"
        )
    return step


def _n_steps(a: np.ndarray, b: np.ndarray, step: float) -> int:
    return int(np.ceil(np.max(np.abs(b - a)) / step - 1e-9))


def joint_steps(start: object, goal: object, step_deg: float) -> Iterator[np.ndarray]:
    """The postures of a straight move in joint space from ``start`` to ``goal``, one at a time, without ``start``.

    The line is cut into equal steps so that no joint moves more than
    ``step_deg`` degrees a step; the last posture is the (clamped) goal.
    Nothing if the body is already at the goal. Each posture is computed
    when it is asked for, so a consumer that stops early pays only for what it took.
    """
    step = check_step(step_deg)
    a, b = as_posture(start), as_posture(goal)
    steps = _n_steps(a, b, step)
    return (as_posture(a + (b - a) * (i / steps)) for i in range(1, steps + 1))


def joint_path(start: object, goal: object, step_deg: float) -> np.ndarray:
    """Every posture of :func:`joint_steps` as an (N, 10) array; empty (0, 10) if the body is at the goal."""
    postures = list(joint_steps(start, goal, step_deg))
    return np.stack(postures) if postures else np.zeros((0, as_posture(start).shape[0]))


def step_at_speed(start: object, goal: object, speed_deg_s: float, dt_s: float) -> tuple[np.ndarray, bool]:
    """The next posture of a move at ``speed_deg_s`` (fastest joint) after ``dt_s`` seconds, and whether it is the goal.

    The posture is the first of :func:`joint_path` with step ``speed_deg_s * dt_s``
    (any positive step, however small: only the first posture is computed).
    """
    if not (math.isfinite(speed_deg_s) and speed_deg_s > 0 and math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"speed and time step must be positive, got {speed_deg_s} deg/s and {dt_s} s")
    a, b = as_posture(start), as_posture(goal)
    steps = _n_steps(a, b, min(speed_deg_s * dt_s, MAX_STEP_DEG))
    if steps <= 1:
        return b, True
    return as_posture(a + (b - a) * (1 / steps)), False
