"""A phase-1 frame: what the robot saw and felt at one moment (shared by phase 1 and its render workers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One phase-1 observation: the ``posture`` at the frame's time, its ``value`` H(posture),
    and the ``key`` F(image) of what the robot saw."""

    index: int
    posture: np.ndarray
    value: np.ndarray
    key: np.ndarray
