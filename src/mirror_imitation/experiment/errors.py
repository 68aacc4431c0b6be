"""Pose errors as researchers report them: degrees per joint and millimetres per hand.

NMAE (:func:`~mirror_imitation.core.joints.nmae_per_posture`) is the paper's
error; it divides each joint's error by that joint's range. Beside it a run
reports what a robot-learning reader compares across papers:

- the mean absolute error of each of the 10 named joints, in degrees, and its
  mean over the 10 DoF and over the 8 that babbling moves;
- each hand's position error in millimetres: the distance between the hand of
  the posture taken and the hand of the target posture, both placed by the
  forward kinematics of the icub-models URDF
  (:class:`~mirror_imitation.core.kinematics.ArmKinematics`). The hand is the
  wrist point (the origin of ``<side>_wrist_1``), which wrist_prosup moves by
  2-3 mm at most.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, as_postures
from mirror_imitation.core.kinematics import ArmKinematics

HANDS: tuple[str, ...] = ("right", "left")
"""The hands in the order of :attr:`PoseErrors.hand_mm`: the right arm's 5 joints come first in a posture."""


@lru_cache(maxsize=1)
def _arms() -> tuple[ArmKinematics, ArmKinematics]:
    return ArmKinematics("r"), ArmKinematics("l")


def hand_positions_m(postures: object) -> np.ndarray:
    """The (N, 2, 3) positions in metres of the right and the left hand (wrist point) of postures (N, 10) degrees."""
    p = as_postures(postures, clamp=False)
    right, left = _arms()
    return np.stack([right.forward(p[:, :5]), left.forward(p[:, 5:])], axis=1)


def hand_errors_mm(taken: object, target: object) -> np.ndarray:
    """The (N, 2) distances in millimetres between the right and left hands of ``taken`` and of ``target``."""
    a, b = as_postures(taken, clamp=False), as_postures(target, clamp=False)
    if a.shape != b.shape:
        raise ValueError(f"taken postures {a.shape} and targets {b.shape} must have the same shape")
    return np.linalg.norm(hand_positions_m(a) - hand_positions_m(b), axis=2) * 1000.0


def joint_errors_deg(taken: object, target: object) -> np.ndarray:
    """The (N, 10) absolute errors in degrees of each joint of ``taken`` against ``target``."""
    a, b = as_postures(taken, clamp=False), as_postures(target, clamp=False)
    if a.shape != b.shape:
        raise ValueError(f"taken postures {a.shape} and targets {b.shape} must have the same shape")
    return np.abs(a - b)


@dataclass(frozen=True)
class PoseErrors:
    """One test set's errors in physical units, averaged over its postures.

    ``joints_deg``: the mean absolute error of each joint (in :data:`JOINT_NAMES`
    order); ``mae_deg`` / ``mae_moving_deg``: their mean over the 10 DoF / the 8
    moving ones; ``hand_mm``: the mean position error of the right and the left hand.
    """

    joints_deg: tuple[float, ...]
    mae_deg: float
    mae_moving_deg: float
    hand_mm: tuple[float, float]

    def joints(self) -> dict[str, float]:
        """The per-joint errors named: ``{'r_shoulder_pitch': ..., ...}``."""
        return dict(zip(JOINT_NAMES, self.joints_deg, strict=True))


def pose_errors(taken: object, target: object) -> PoseErrors:
    """The :class:`PoseErrors` of the postures ``taken`` (N, 10) against their ``target`` (degrees)."""
    per = joint_errors_deg(taken, target)
    hands = hand_errors_mm(taken, target).mean(axis=0)
    return PoseErrors(
        joints_deg=tuple(float(e) for e in per.mean(axis=0)),
        mae_deg=float(per.mean()),
        mae_moving_deg=float(per[:, MOVING_DOF].mean()),
        hand_mm=(float(hands[0]), float(hands[1])),
    )
