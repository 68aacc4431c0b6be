"""Pose errors in degrees and millimetres: per joint, per hand, and in a run's metrics."""

import numpy as np
import pytest

from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE
from mirror_imitation.core.kinematics import ArmKinematics
from mirror_imitation.experiment.errors import hand_errors_mm, joint_errors_deg, pose_errors

POSE = np.array([-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])


def test_a_posture_against_itself_errs_nothing() -> None:
    errors = pose_errors(np.stack([POSE, REST_POSTURE]), np.stack([POSE, REST_POSTURE]))
    assert errors.mae_deg == 0.0 and errors.hand_mm == (0.0, 0.0)
    assert list(errors.joints()) == list(JOINT_NAMES)


def test_joint_errors_are_absolute_degrees_named_by_joint() -> None:
    taken = np.stack([POSE, POSE])
    target = taken.copy()
    target[0, 3] += 10.0  # r_elbow 10 degrees off in one of two postures
    target[1, 6] -= 4.0  # l_shoulder_roll 4 degrees off in the other
    errors = pose_errors(taken, target)
    assert errors.joints()["r_elbow"] == pytest.approx(5.0)
    assert errors.joints()["l_shoulder_roll"] == pytest.approx(2.0)
    assert errors.mae_deg == pytest.approx(14.0 / 20)
    assert errors.mae_moving_deg == pytest.approx(14.0 / 16)
    assert joint_errors_deg(taken, target)[0, 3] == pytest.approx(10.0)


def test_hand_errors_follow_the_forward_kinematics_of_each_arm() -> None:
    target = POSE.copy()
    target[3] += 20.0  # the right elbow moves the right hand only
    mm = hand_errors_mm(POSE, target)[0]
    wrist = ArmKinematics("r").forward(np.stack([POSE[:5], target[:5]]))
    assert mm[0] == pytest.approx(np.linalg.norm(wrist[0] - wrist[1]) * 1000.0)
    assert 20.0 < mm[0] < 300.0 and mm[1] == 0.0
    turned = POSE.copy()
    turned[[4, 9]] = 60.0  # wrist_prosup turns the forearm: the wrist point moves only a little
    assert (hand_errors_mm(POSE, turned) < 5.0).all()


def test_mismatched_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="same shape"):
        hand_errors_mm(np.stack([POSE, POSE]), POSE)
    with pytest.raises(ValueError, match="same shape"):
        joint_errors_deg(np.stack([POSE, POSE]), POSE)
