"""The iCub's arm joints as the paper uses them: names, ranges, rest pose, validation.

A *posture* is a vector of 10 joint angles in degrees, right arm first, then
left arm, each arm in the order shoulder_pitch, shoulder_roll, shoulder_yaw,
elbow, wrist_prosup (the paper's order). Every function that takes a posture
validates it with :func:`as_posture` / :func:`as_postures`, which reject wrong
shapes and non-finite values and clamp angles into the paper's ranges.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

ARM_JOINTS: tuple[str, ...] = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup")
"""The five joints of one arm, in the paper's order."""

JOINT_NAMES: tuple[str, ...] = tuple(f"r_{j}" for j in ARM_JOINTS) + tuple(f"l_{j}" for j in ARM_JOINTS)
"""The paper's 10 DoF, named as in the icub-models URDF: right arm, then left arm."""

N_DOF = len(JOINT_NAMES)

_ARM_RANGES = ((-94.5, 9.45), (0.0, 160.8), (-36.27, 79.56), (15.385, 105.8), (-90.0, 90.0))

PAPER_RANGES_DEG: np.ndarray = np.array(_ARM_RANGES * 2, dtype=np.float64)
"""(10, 2) lower and upper limit of each DoF in degrees, as used by the paper (and by NMAE)."""
PAPER_RANGES_DEG.setflags(write=False)

RANGE_SPAN_DEG: np.ndarray = PAPER_RANGES_DEG[:, 1] - PAPER_RANGES_DEG[:, 0]
"""(10,) width of each joint's range in degrees: the NMAE normaliser."""
RANGE_SPAN_DEG.setflags(write=False)

ARM_REST_DEG: tuple[float, ...] = (-30.0, 30.0, 0.0, 45.0, 0.0)
"""One arm's rest pose: the iCub's usual 'home' posture, arm bent forward."""

REST_POSTURE: np.ndarray = np.array(ARM_REST_DEG * 2, dtype=np.float64)
"""Both arms at rest; also the posture every robot starts in."""
REST_POSTURE.setflags(write=False)

MOVING_DOF: np.ndarray = np.array([i for i, n in enumerate(JOINT_NAMES) if not n.endswith("wrist_prosup")])
"""Indices of the 8 DoF that babbling moves (wrist_prosup always stays at 0)."""
MOVING_DOF.setflags(write=False)


def as_postures(x: object, *, clamp: bool = True) -> np.ndarray:
    """Validate postures: an array-like of shape (N, 10) or (10,) in degrees.

    Args:
        x: the posture(s).
        clamp: clamp every angle into :data:`PAPER_RANGES_DEG` (the default);
            with ``False`` out-of-range angles are kept as they are.

    Returns:
        A new float64 array of shape (N, 10) (a single posture becomes N=1).

    Raises:
        ValueError: the shape is not (N, 10) or an angle is NaN or infinite.
    """
    try:
        arr = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"a posture must be numbers (10 joint angles in degrees); got {x!r}") from err
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != N_DOF:
        got = arr.shape[-1] if arr.ndim >= 1 else 0
        raise ValueError(
            f"a posture has {N_DOF} joint angles in degrees ({', '.join(JOINT_NAMES)}); "
            f"got {got} angle(s) (array shape {arr.shape})"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = map(int, np.argwhere(bad)[0])
        raise ValueError(
            f"posture {row} has a non-finite angle {arr[row, col]} for {JOINT_NAMES[col]}; give a number in degrees"
        )
    if clamp:
        np.clip(arr, PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1], out=arr)
    return arr


def as_posture(x: object, *, clamp: bool = True) -> np.ndarray:
    """Validate one posture of 10 angles in degrees; returns a float64 (10,) array.

    Angles outside the paper's ranges are clamped unless ``clamp=False``.
    """
    arr = np.array(x, dtype=np.float64) if not isinstance(x, np.ndarray) else x
    if np.ndim(arr) != 1:
        raise ValueError(f"expected one posture of {N_DOF} angles, got an array of shape {np.shape(arr)}")
    return as_postures(arr, clamp=clamp)[0]


def parse_posture(text: str) -> np.ndarray:
    """Parse ``"a1,...,a10"`` (degrees, paper order) into a validated, clamped posture."""
    parts = [p for p in text.replace(" ", "").split(",") if p != ""]
    try:
        values = [float(p) for p in parts]
    except ValueError as err:
        raise ValueError(f"cannot read posture {text!r}: give {N_DOF} comma-separated numbers in degrees") from err
    return as_posture(values)


def posture_to_dict(posture: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Name each angle of a posture: ``{'r_shoulder_pitch': ..., ...}``."""
    p = as_posture(posture, clamp=False)
    return {name: float(a) for name, a in zip(JOINT_NAMES, p, strict=True)}


def posture_from_dict(angles: Mapping[str, float], base: Sequence[float] | np.ndarray = REST_POSTURE) -> np.ndarray:
    """Build a posture from named angles; joints not named keep their value in ``base``."""
    unknown = sorted(set(angles) - set(JOINT_NAMES))
    if unknown:
        raise ValueError(f"unknown joint name(s) {unknown}; known: {', '.join(JOINT_NAMES)}")
    p = as_posture(base, clamp=False).copy()
    for name, value in angles.items():
        p[JOINT_NAMES.index(name)] = value
    return as_posture(p)


def mirror_posture(posture: Sequence[float] | np.ndarray) -> np.ndarray:
    """Swap the arms: the posture a mirror image of the robot would show.

    The iCub's arms are mirror-symmetric in joint space, so the reflection of
    a posture exchanges the right arm's five angles with the left arm's.
    """
    p = as_postures(posture, clamp=False)
    out = np.concatenate([p[:, 5:], p[:, :5]], axis=1)
    return out[0] if np.ndim(posture) == 1 else out


def nmae_per_posture(imitated: object, target: object, dof: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
    """The paper's NMAE of each posture, in percent: mean_j |target_j - imitated_j| / range_j * 100.

    Args:
        imitated: (N, 10) or (10,) postures of the imitating robot, degrees.
        target: postures of the same shape that the imitator should have taken.
        dof: the DoF indices to average over (default: all 10, as in the paper;
            :data:`MOVING_DOF` gives the 8 that babbling moves).

    Returns:
        (N,) errors in percent.
    """
    a = as_postures(imitated, clamp=False)
    b = as_postures(target, clamp=False)
    if a.shape != b.shape:
        raise ValueError(f"imitated postures {a.shape} and targets {b.shape} must have the same shape")
    cols = np.arange(N_DOF) if dof is None else np.asarray(dof, dtype=int)
    return np.mean(np.abs(a[:, cols] - b[:, cols]) / RANGE_SPAN_DEG[cols], axis=1) * 100.0


def nmae_percent(imitated: object, target: object, dof: Sequence[int] | np.ndarray | None = None) -> float:
    """The paper's NMAE in percent, averaged over all postures given (see :func:`nmae_per_posture`)."""
    return float(np.mean(nmae_per_posture(imitated, target, dof)))
