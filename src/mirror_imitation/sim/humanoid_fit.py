"""How a human-shaped arm takes an iCub posture: a per-arm fit of its joints to the iCub's arm directions.

The iCub's 10 angles do not copy one to one onto a human arm (other joint
axes, other zero posture: the CMU humanoid's is a T-pose). What carries over
is where the arm points: the iCub's forward kinematics gives, per arm, the
direction of the upper arm (its shoulder-yaw axis) and of the forearm (elbow
to wrist) in the robot's root frame, and the humanoid's shoulder (``humerus``
rz, ry, rx: Euler angles about z, y, x) and elbow (``radius`` rx) are set so
that its upper arm and forearm point the same ways.

The fit is exact and closed-form: the elbow angle is the angle between the
two directions, and the shoulder's rotation is the one that maps the arm's
rest frame onto (upper arm, plane of the elbow), read back as z-y-x Euler
angles (two branches). With ``shoulder_limits`` the shoulder must also stay
inside the model's joint ranges; a posture whose branches both leave them is
fitted by bounded least squares and keeps an error. The error of a fit is
the largest angle (degrees) between a fitted and a wanted direction.

Nothing here needs MuJoCo: the arm's geometry (:class:`ArmGeometry`) is read
from the model once by :mod:`mirror_imitation.sim.mujoco_humanoid`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from mirror_imitation.core.joints import as_postures
from mirror_imitation.core.kinematics import ArmKinematics

FIT_BOUND_DEG = 5.0
"""A fit whose error exceeds this many degrees is warned about and counted."""
ARM_REST_DIRECTION = np.array([0.0, -1.0, 0.0])
"""The direction of the upper arm and forearm in their own frames (the humanoid's bones run along -y)."""
_BEND = np.array([0.0, 0.0, -1.0])
"""Where the elbow bends the forearm to (about +x), in the upper arm's frame."""
_AXES = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
"""The axes of humerus rz, ry, rx and radius rx in their frames: the fit's closed form needs these."""


@dataclass(frozen=True)
class ArmGeometry:
    """One humanoid arm: ``base`` (3, 3) the rotation of the humerus frame in the world at zero joints,
    ``axes`` (4, 3) the joint axes (humerus rz, ry, rx, radius rx), ``lower`` / ``upper`` (4,) their
    ranges in radians."""

    base: np.ndarray
    axes: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        if not np.allclose(self.axes, _AXES):
            raise ValueError(f"the humanoid's arm joints must turn about z, y, x, x; got axes {self.axes.tolist()}")


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by ``angles`` (radians) about the unit ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3)[None] + s * k[None] + (1.0 - c) * (k @ k)[None]


def arm_directions(arm: ArmGeometry, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The world directions (N, 3) of the upper arm and the forearm for joint angles (N, 4) in radians."""
    q = np.atleast_2d(angles)
    rot = arm.base[None] @ _rotations(arm.axes[0], q[:, 0]) @ _rotations(arm.axes[1], q[:, 1])
    rot = rot @ _rotations(arm.axes[2], q[:, 2])
    upper = rot @ ARM_REST_DIRECTION
    fore = (rot @ _rotations(arm.axes[3], q[:, 3])) @ ARM_REST_DIRECTION
    return upper, fore


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angles (N,) in degrees between unit vectors (N, 3)."""
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def _branches(arm: ArmGeometry, upper: np.ndarray, fore: np.ndarray) -> np.ndarray:
    """The two exact solutions (2, N, 4) in radians that point the arm along ``upper`` and ``fore``."""
    u = upper @ arm.base  # the wanted directions in the humerus frame at zero joints
    f = fore @ arm.base
    cos_elbow = np.clip(np.einsum("ij,ij->i", u, f), -1.0, 1.0)
    elbow = np.arccos(cos_elbow)
    bend = f - u * cos_elbow[:, None]
    norm = np.linalg.norm(bend, axis=1)
    straight = norm < 1e-9  # any plane will do: take one perpendicular to the upper arm
    if straight.any():
        side = np.where(np.abs(u[straight, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
        bend[straight] = np.cross(u[straight], side)
        norm[straight] = np.linalg.norm(bend[straight], axis=1)
    bend /= norm[:, None]
    # the shoulder's rotation maps -y to u and -z to bend: its columns are x = y cross z, y = -u, z = -bend
    m = np.stack([np.cross(u, bend), -u, -bend], axis=2)
    b = np.arcsin(np.clip(-m[:, 2, 0], -1.0, 1.0))
    a = np.arctan2(m[:, 1, 0], m[:, 0, 0])
    c = np.arctan2(m[:, 2, 1], m[:, 2, 2])
    first = np.stack([a, b, c, elbow], axis=1)
    second = np.stack([_wrap(a + np.pi), _wrap(np.pi - b), _wrap(c + np.pi), elbow], axis=1)
    return np.stack([first, second])


def fit_arm(
    arm: ArmGeometry, upper: np.ndarray, fore: np.ndarray, shoulder_limits: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (N, 4) in radians that point ``arm`` along the unit directions ``upper`` and ``fore``
    (N, 3), and each fit's error (N,) in degrees.

    The elbow always stays in its range; with ``shoulder_limits`` the shoulder
    does too (a posture out of its reach is fitted by bounded least squares),
    without them the shoulder is a ball joint and every fit is exact.
    """
    upper, fore = np.atleast_2d(upper), np.atleast_2d(fore)
    branches = _branches(arm, upper, fore)
    lower, top = arm.lower.copy(), arm.upper.copy()
    if not shoulder_limits:
        lower[:3], top[:3] = -np.inf, np.inf
    inside = np.all((branches >= lower - 1e-9) & (branches <= top + 1e-9), axis=2)  # (2, N)
    chosen = np.where(inside[0][:, None] | ~inside[1][:, None], branches[0], branches[1])
    outside = np.flatnonzero(~inside.any(axis=0))
    if outside.size:
        chosen[outside] = _least_squares(arm, upper[outside], fore[outside], branches[:, outside], lower, top)
    got_upper, got_fore = arm_directions(arm, chosen)
    error = np.maximum(_angle_deg(got_upper, upper), _angle_deg(got_fore, fore))
    return chosen, error


def _least_squares(
    arm: ArmGeometry, upper: np.ndarray, fore: np.ndarray, starts: np.ndarray, lower: np.ndarray, top: np.ndarray
) -> np.ndarray:
    """The angles (N, 4) inside [lower, top] nearest to pointing along ``upper`` and ``fore``, from each start."""
    from scipy.optimize import least_squares

    lo, hi = np.maximum(lower, -np.pi), np.minimum(top, np.pi)
    out = np.empty((len(upper), 4))
    for i in range(len(upper)):

        def residual(q: np.ndarray, i: int = i) -> np.ndarray:
            u, f = arm_directions(arm, q[None])
            return np.concatenate([u[0] - upper[i], f[0] - fore[i]])

        best, cost = starts[0, i], np.inf
        for start in starts[:, i]:
            found = least_squares(residual, np.clip(start, lo, hi), bounds=(lo, hi))
            if found.cost < cost:
                best, cost = found.x, found.cost
        out[i] = best
    return out


@cache
def icub_arms() -> tuple[ArmKinematics, ArmKinematics]:
    """The kinematics of the iCub's right and left arm (read once)."""
    return ArmKinematics("r"), ArmKinematics("l")


def icub_directions(postures: object) -> tuple[np.ndarray, np.ndarray]:
    """The iCub's upper-arm and forearm directions (N, 2, 3) each, right arm first, for postures (N, 10)."""
    p = as_postures(postures)
    uppers, fores = [], []
    for i, kin in enumerate(icub_arms()):
        _, _, upper, fore = kin.segments(p[:, 5 * i : 5 * i + 5])
        uppers.append(upper)
        fores.append(fore)
    return np.stack(uppers, axis=1), np.stack(fores, axis=1)


def fit_postures(
    arms: tuple[ArmGeometry, ArmGeometry], postures: object, shoulder_limits: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Fit both humanoid ``arms`` (right, left) to iCub postures (N, 10) in degrees: the joint angles
    (N, 2, 4) in radians and each posture's error (N,) in degrees, the worse of its two arms.

    The mirror convention holds: the humanoid's right arm takes the iCub's ``r_`` angles.
    """
    upper, fore = icub_directions(postures)
    angles, errors = [], []
    for i, arm in enumerate(arms):
        q, err = fit_arm(arm, upper[:, i], fore[:, i], shoulder_limits)
        angles.append(q)
        errors.append(err)
    return np.stack(angles, axis=1), np.maximum(errors[0], errors[1])
