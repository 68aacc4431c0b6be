"""Smooth movement as pure interpolation, outside any backend."""

import numpy as np
import pytest

from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.sim.motion import check_step, joint_path, steps_at_speed

POSE = np.array([-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])


def test_joint_path_takes_small_steps_ending_at_the_goal() -> None:
    path = joint_path(REST_POSTURE, POSE, step_deg=4.0)
    assert path.shape == (int(np.ceil(60.0 / 4.0)), 10)
    np.testing.assert_array_equal(path[-1], POSE)
    steps = np.diff(np.vstack([REST_POSTURE, path]), axis=0)
    assert np.abs(steps).max() <= 4.0 + 1e-9
    assert joint_path(POSE, POSE, 3.0).shape == (0, 10)


def test_joint_path_clamps_the_goal() -> None:
    goal = POSE.copy()
    goal[0] = -500.0
    assert joint_path(REST_POSTURE, goal, 10.0)[-1, 0] == -94.5


@pytest.mark.parametrize("bad", [0, -1.0, float("inf"), float("nan"), 361.0, True, "3"])
def test_bad_steps_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="step_deg"):
        check_step(bad)
    with pytest.raises(ValueError, match="step_deg"):
        joint_path(REST_POSTURE, POSE, bad)  # type: ignore[arg-type]


def test_speed_and_time_step_give_the_step() -> None:
    np.testing.assert_array_equal(steps_at_speed(REST_POSTURE, POSE, 40.0, 0.1), joint_path(REST_POSTURE, POSE, 4.0))
    with pytest.raises(ValueError, match="positive"):
        steps_at_speed(REST_POSTURE, POSE, 0.0, 0.1)
