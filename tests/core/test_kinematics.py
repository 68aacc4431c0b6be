"""Arm forward kinematics against PyBullet, and arm-only inverse kinematics."""

import numpy as np
import pytest

from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.core.kinematics import ArmKinematics
from mirror_imitation.sim.pybullet_icub import PyBulletICub as Robot


def random_arm_postures(n: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).uniform(PAPER_RANGES_DEG[:5, 0], PAPER_RANGES_DEG[:5, 1], (n, 5))
    q[:, 4] = 0.0
    return q


@pytest.mark.parametrize("side", ["r", "l"])
def test_forward_kinematics_matches_pybullet(side: str) -> None:
    kin = ArmKinematics(side)
    q = random_arm_postures(10, seed=1)
    with Robot() as robot:
        for arm in q:
            posture = robot.posture
            posture[(0 if side == "r" else 5) : (5 if side == "r" else 10)] = arm
            robot.set_posture(posture)
            np.testing.assert_allclose(kin.forward(arm)[0], robot.link_position(f"{side}_wrist_pitch"), atol=1e-6)


def test_arms_are_mirror_symmetric_in_joint_space() -> None:
    q = random_arm_postures(50, seed=2)
    right, left = ArmKinematics("r").forward(q), ArmKinematics("l").forward(q)
    np.testing.assert_allclose(right * [1, -1, 1], left, atol=1e-3)


def test_ik_reaches_reachable_targets() -> None:
    """Targets made by FK of random in-range postures are reachable by construction.

    DLS from the rest pose, retried from a mid-range pose, reached 2000/2000
    such targets within 5 mm when measured (median 0.07 mm); we allow a 3%
    miss rate for unlucky draws, and demand sub-millimetre median precision.
    """
    kin = ArmKinematics("r")
    q = random_arm_postures(300, seed=3)
    targets = kin.forward(q)
    solution, err = kin.inverse(targets, tolerance_m=0.005)
    assert np.mean(err <= 0.005) >= 0.97
    assert np.median(err) < 0.001
    np.testing.assert_allclose(np.linalg.norm(kin.forward(solution) - targets, axis=1), err, atol=1e-12)
    inside = (solution >= PAPER_RANGES_DEG[:5, 0] - 1e-9) & (solution <= PAPER_RANGES_DEG[:5, 1] + 1e-9)
    assert inside.all(), "IK must keep every joint inside the paper's ranges"
    assert np.all(solution[:, 4] == 0.0), "IK must leave wrist_prosup at 0"


def test_ik_rejects_far_targets_and_bad_input() -> None:
    kin = ArmKinematics("l")
    _, err = kin.inverse(np.array([[2.0, 0.0, 0.0]]))
    assert err[0] > 1.0
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        kin.inverse(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="side"):
        ArmKinematics("x")
