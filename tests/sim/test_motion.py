"""Smooth movement as pure interpolation, outside any backend."""

import itertools

import numpy as np
import pytest

from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.sim.motion import MIN_STEP_DEG, check_step, joint_path, joint_steps, step_at_speed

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


@pytest.mark.parametrize("bad", [0, -1.0, 1e-300, 0.009, float("inf"), float("nan"), 361.0, True, "3"])
def test_bad_steps_are_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="step_deg"):
        check_step(bad)
    with pytest.raises(ValueError, match="step_deg"):
        joint_path(REST_POSTURE, POSE, bad)  # type: ignore[arg-type]


def test_speed_and_time_step_give_the_first_posture_of_the_path() -> None:
    path = joint_path(REST_POSTURE, POSE, 4.0)
    posture, arrived = step_at_speed(REST_POSTURE, POSE, 40.0, 0.1)
    np.testing.assert_array_equal(posture, path[0])
    assert not arrived
    last, arrived = step_at_speed(path[-2], POSE, 40.0, 0.1)
    np.testing.assert_array_equal(last, POSE)
    assert arrived
    with pytest.raises(ValueError, match="positive"):
        step_at_speed(REST_POSTURE, POSE, 0.0, 0.1)


def test_a_tiny_step_costs_only_the_postures_taken() -> None:
    """A step of 1e-12 degrees would make a path of 1e14 postures: one step is computed at once."""
    posture, arrived = step_at_speed(REST_POSTURE, POSE, 1e-10, 0.01)
    assert not arrived and np.abs(posture - REST_POSTURE).max() <= 1e-12
    first = list(itertools.islice(joint_steps(REST_POSTURE, POSE, MIN_STEP_DEG), 3))
    assert len(first) == 3
    np.testing.assert_array_equal(np.stack(first), joint_path(REST_POSTURE, POSE, MIN_STEP_DEG)[:3])
