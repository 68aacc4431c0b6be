"""The camera a body renders through: a pinhole in front of the robot, optionally mirrored.

Positions are in metres in the robot's root frame (the robot faces -x, its
left arm is on -y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_OFFSET_M = 1.0
"""The largest camera offset on any axis a run takes (metres): the camera stands 1.2 m from the robot,
and farther off the robot leaves the view (``render`` takes any offset, and warns when the robot is not in view)."""


def check_offset(offset: tuple[float, float, float], what: str) -> None:
    """Refuse a camera offset beyond :data:`MAX_OFFSET_M` on an axis (the robot would be out of view)."""
    if np.abs(np.asarray(offset, dtype=np.float64)).max() > MAX_OFFSET_M:
        raise ValueError(
            f"{what} must be within {MAX_OFFSET_M:g} m on each axis, got {tuple(offset)!r}: "
            "the robot would be out of view"
        )


MAX_EYE_M = 0.2
"""The largest sideways shift of the camera (``--eye``) a run takes, metres."""


def check_eye(value: object) -> float:
    """The camera's sideways shift ``body.eye`` as a float within :data:`MAX_EYE_M` metres, or one error line."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"body.eye (--eye) must be a number of metres, got {value!r}")
    if abs(value) > MAX_EYE_M:
        raise ValueError(
            f"body.eye (--eye) must be within {MAX_EYE_M:g} m of the midline, got {value!r}: an iCub eye sits "
            "0.034 m to a side"
        )
    return float(value)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in front of the robot (world frame = robot root frame, metres).

    The default keeps both arms in the frame for any in-range posture.
    ``offset`` shifts eye and target together (a changed viewpoint);
    ``mirror`` flips the image left-right, as a mirror would.
    """

    eye: tuple[float, float, float] = (-1.2, 0.0, 0.25)
    target: tuple[float, float, float] = (0.0, 0.0, 0.12)
    fov_deg: float = 60.0
    size: int = 224
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mirror: bool = False

    def __post_init__(self) -> None:
        for name in ("eye", "target", "offset"):
            v = getattr(self, name)
            if len(v) != 3 or not np.isfinite(v).all():
                raise ValueError(f"camera {name} must be 3 finite numbers (metres), got {v!r}")
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"camera fov_deg must be in [1, 170], got {self.fov_deg}")
        if not 16 <= self.size <= 2048:
            raise ValueError(f"camera size must be in [16, 2048] pixels, got {self.size}")
        if np.allclose(self.eye, self.target):
            raise ValueError("camera eye and target must differ")
