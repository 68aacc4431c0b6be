"""Arm-only kinematics of the iCub, read from the icub-models URDF.

Forward kinematics composes the URDF joint transforms from ``root_link`` to
the wrist (the origin of link ``<side>_wrist_1``), vectorised over many
postures at once. Inverse kinematics is a batched damped-least-squares loop
that moves only the four arm joints that position the wrist (shoulder pitch,
roll, yaw and elbow) and keeps the torso fixed; PyBullet's own
``calculateInverseKinematics`` moves the torso and legs and breaks the
joint limits, so it is not used.

Positions are in metres in the robot's root frame, which is PyBullet's world
frame because the base is fixed at the origin (the robot faces -x, its left
arm is on -y).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mirror_imitation.core.joints import ARM_JOINTS, ARM_REST_DEG, PAPER_RANGES_DEG

IK_JOINTS: tuple[str, ...] = ARM_JOINTS[:4]
"""The joints IK moves; wrist_prosup does not move the wrist point and stays 0."""

WRIST_LINK = "wrist_1"

IK_STARTS_DEG: tuple[tuple[float, ...], ...] = (ARM_REST_DEG, (-60.0, 80.0, 20.0, 60.0, 0.0))
"""Start postures of IK: the rest pose, then a mid-range posture for targets the first missed."""

_STALL_WINDOW = 15
_STALL_GAIN_M = 0.0005


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) transform parent -> joint frame
    axis: np.ndarray  # (3,) unit axis in the joint frame


def urdf_path() -> Path:
    """The iCubGazeboV2_7 URDF of the icub-models package.

    Raises:
        ModuleNotFoundError: icub-models is not installed (with the pip command).
    """
    try:
        import icub_models
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError("the iCub model needs icub-models: pip install icub-models==3.2.0") from err
    return Path(icub_models.get_model_file("iCubGazeboV2_7"))


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@lru_cache(maxsize=4)
def _chain(urdf: str, side: str) -> tuple[_Joint, ...]:
    """The joints from root_link to ``<side>_wrist_1``, root first."""
    root = ET.parse(urdf).getroot()
    by_child: dict[str, _Joint] = {}
    for j in root.findall("joint"):
        o = j.find("origin")
        xyz = [float(v) for v in (o.get("xyz", "0 0 0").split() if o is not None else "0 0 0".split())]
        rpy = [float(v) for v in (o.get("rpy", "0 0 0").split() if o is not None else "0 0 0".split())]
        t = np.eye(4)
        t[:3, :3] = _rpy_matrix(*rpy)
        t[:3, 3] = xyz
        ax = j.find("axis")
        axis = np.array([float(v) for v in ax.get("xyz").split()]) if ax is not None else np.zeros(3)
        norm = np.linalg.norm(axis)
        axis = axis / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
        joint = _Joint(j.get("name"), j.get("type"), j.find("parent").get("link"), j.find("child").get("link"), t, axis)
        by_child[joint.child] = joint
    chain: list[_Joint] = []
    link = f"{side}_{WRIST_LINK}"
    while link in by_child:
        joint = by_child[link]
        chain.append(joint)
        link = joint.parent
    if link != "root_link" or not chain:
        raise ValueError(f"{urdf} has no chain from root_link to {side}_{WRIST_LINK}")
    chain.reverse()
    # The last joint (wrist_pitch) only places the wrist frame; its angle does not move the wrist point.
    return tuple(chain)


def _axis_rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations by ``angles`` (rad) about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3)[None] + s * k[None] + (1.0 - c) * (k @ k)[None]


class ArmKinematics:
    """Forward and inverse kinematics of one arm (``side`` = ``'r'`` or ``'l'``).

    Angles are the arm's five paper joints in degrees (shoulder_pitch,
    shoulder_roll, shoulder_yaw, elbow, wrist_prosup); the torso and the
    wrist pitch are held at 0.
    """

    def __init__(self, side: str, urdf: str | Path | None = None) -> None:
        if side not in ("r", "l"):
            raise ValueError(f"side must be 'r' or 'l', got {side!r}")
        self.side = side
        # Fold every joint that stays still (torso, fixed joints, wrist pitch) into
        # constant transforms between the five arm joints.
        arm = {f"{side}_{n}": i for i, n in enumerate(ARM_JOINTS)}
        segments: list[tuple[np.ndarray, np.ndarray, int]] = []
        acc = np.eye(4)
        for joint in _chain(str(urdf or urdf_path()), side):
            acc = acc @ joint.origin
            if joint.name in arm:
                segments.append((acc, joint.axis, arm[joint.name]))
                acc = np.eye(4)
        self._segments = tuple(segments)
        self._tip = acc[:3, 3].copy()
        self.shoulder = self._forward(np.zeros((1, 5)))[2][0, 0]
        """Position (3,) of the shoulder pitch axis: the arm's fixed base point."""
        self.reach = float(sum(np.linalg.norm(c[:3, 3]) for c, _, _ in self._segments[1:]) + np.linalg.norm(self._tip))
        """An upper bound of the wrist's distance from :attr:`shoulder` (metres)."""

    def forward(self, arm_deg: np.ndarray) -> np.ndarray:
        """Wrist positions (N, 3) in metres for arm angles (N, 5) or (5,) in degrees."""
        return self._forward(np.atleast_2d(np.asarray(arm_deg, dtype=np.float64)))[0]

    def segments(self, arm_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The arm's segments for arm angles (N, 5) or (5,) in degrees: ``(elbow, wrist, upper, fore)``.

        ``elbow`` (N, 3) is the elbow joint's origin and ``wrist`` (N, 3) the
        wrist point (metres); ``upper`` (N, 3) is the unit direction of the
        upper arm (the shoulder-yaw axis, pointing from the shoulder to the
        elbow) and ``fore`` (N, 3) the unit direction from the elbow to the wrist.
        """
        wrist, axes, origins = self._forward(np.atleast_2d(np.asarray(arm_deg, dtype=np.float64)))
        elbow = origins[:, 3]
        upper = axes[:, 2] * np.sign(np.einsum("ij,ij->i", axes[:, 2], elbow - origins[:, 2]))[:, None]
        fore = wrist - elbow
        fore /= np.linalg.norm(fore, axis=1, keepdims=True)
        return elbow, wrist, upper / np.linalg.norm(upper, axis=1, keepdims=True), fore

    def _forward(self, arm_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wrist positions (N,3), and world axes (N,4,3) and origins (N,4,3) of the IK joints."""
        n = arm_deg.shape[0]
        q = np.deg2rad(arm_deg)
        rot = np.broadcast_to(np.eye(3), (n, 3, 3))
        pos = np.zeros((n, 3))
        axes, origins = np.zeros((n, 4, 3)), np.zeros((n, 4, 3))
        for const, axis, i in self._segments:
            pos = pos + rot @ const[:3, 3]
            rot = rot @ const[:3, :3]
            if i < len(IK_JOINTS):
                axes[:, i] = rot @ axis
                origins[:, i] = pos
            rot = rot @ _axis_rotations(axis, q[:, i])
        return pos + rot @ self._tip, axes, origins

    def inverse(
        self,
        targets: np.ndarray,
        *,
        starts_deg: tuple[tuple[float, ...], ...] = IK_STARTS_DEG,
        iterations: int = 150,
        damping: float = 0.02,
        tolerance_m: float = 0.005,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve arm angles that put the wrist at ``targets`` (N, 3) metres.

        Damped least squares on the four IK joints, clamped to the paper's
        ranges after every step; wrist_prosup stays 0. A target not reached
        from the first start posture is tried again from the next one.

        Args:
            targets: wrist targets in the root frame, metres.
            starts_deg: arm postures (5 angles each) to start from, in order.
            iterations: maximum number of iterations per start.
            damping: the DLS damping factor (metres).
            tolerance_m: a target counts as reached within this distance.

        Returns:
            ``(arm_deg (N, 5), error_m (N,))``: the solutions and the
            remaining wrist-to-target distance; reached = error <= tolerance.
        """
        tgt = np.atleast_2d(np.asarray(targets, dtype=np.float64))
        if tgt.ndim != 2 or tgt.shape[1] != 3 or not np.isfinite(tgt).all():
            raise ValueError(f"targets must be finite (N, 3) positions in metres, got shape {tgt.shape}")
        q = np.zeros((len(tgt), 5))
        err = np.full(len(tgt), np.inf)
        # Targets beyond the arm's length are unreachable whatever the angles.
        todo = np.flatnonzero(np.linalg.norm(tgt - self.shoulder, axis=1) <= self.reach + tolerance_m)
        for start in starts_deg:
            if todo.size == 0:
                break
            q_s, err_s = self._dls(tgt[todo], np.asarray(start, dtype=np.float64), iterations, damping, tolerance_m)
            better = err_s < err[todo]
            q[todo[better]], err[todo[better]] = q_s[better], err_s[better]
            todo = todo[err[todo] > tolerance_m]
        return q, err

    def _dls(
        self, tgt: np.ndarray, start: np.ndarray, iterations: int, damping: float, tol: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """One damped-least-squares run from ``start``; gives up on targets that stop improving."""
        lo, hi = PAPER_RANGES_DEG[:4, 0], PAPER_RANGES_DEG[:4, 1]
        q = np.repeat(start[None, :], len(tgt), axis=0)
        q[:, 4] = 0.0
        active = np.ones(len(tgt), dtype=bool)
        err = np.full(len(tgt), np.inf)
        checkpoint = err.copy()
        lam2 = damping**2
        for it in range(iterations):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            pos, axes, origins = self._forward(q[idx])
            e = tgt[idx] - pos
            err[idx] = np.linalg.norm(e, axis=1)
            jac = np.cross(axes, pos[:, None, :] - origins).transpose(0, 2, 1)  # (n, 3, 4), per radian
            jjt = jac @ jac.transpose(0, 2, 1) + lam2 * np.eye(3)
            step = (jac.transpose(0, 2, 1) @ np.linalg.solve(jjt, e[:, :, None]))[:, :, 0]
            q[idx, :4] = np.clip(q[idx, :4] + np.rad2deg(step), lo, hi)
            stop = err[idx] <= tol * 0.1
            if it % _STALL_WINDOW == _STALL_WINDOW - 1:
                stop |= checkpoint[idx] - err[idx] < _STALL_GAIN_M
                checkpoint[idx] = err[idx]
            active[idx[stop]] = False
        return q, np.linalg.norm(tgt - self.forward(q), axis=1)
