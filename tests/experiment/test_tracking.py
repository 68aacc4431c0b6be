"""The tracking measure: the sweep of each moving joint, the matching joint, the slope and r per joint."""

import numpy as np
import pytest

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, PAPER_RANGES_DEG, REST_POSTURE, mirror_posture
from mirror_imitation.experiment.tracking import line_fit, matching_joint, sweep, table, tracking


def test_each_moving_joint_is_swept_alone_over_its_range_from_rest() -> None:
    swept = sweep(5)
    assert swept.postures.shape == (8 * 5, 10)
    assert list(dict.fromkeys(swept.joint.tolist())) == MOVING_DOF.tolist()
    for j in MOVING_DOF:
        rows = swept.postures[swept.joint == j]
        assert np.allclose(rows[:, j], np.linspace(*PAPER_RANGES_DEG[j], 5))
        others = np.delete(rows, j, axis=1)
        assert np.array_equal(others, np.broadcast_to(np.delete(REST_POSTURE, j), others.shape))
    assert np.array_equal(swept.values(3), swept.postures[swept.joint == 3, 3])


@pytest.mark.parametrize("steps", [1, 0, 201, 2.5, True, "9"])
def test_a_sweep_of_too_few_or_too_many_steps_is_refused(steps) -> None:
    with pytest.raises(ValueError, match="--steps"):
        sweep(steps)


def test_with_a_mirror_the_other_arm_imitates() -> None:
    r_elbow, l_elbow = JOINT_NAMES.index("r_elbow"), JOINT_NAMES.index("l_elbow")
    assert matching_joint(r_elbow, mirror=True) == l_elbow and matching_joint(l_elbow, mirror=True) == r_elbow
    assert matching_joint(r_elbow, mirror=False) == r_elbow
    posture = np.arange(10.0)
    for j in range(10):  # the convention of mirror_posture: the target's matching joint holds the twin's value
        assert mirror_posture(posture)[matching_joint(j, True)] == posture[j]


def test_slope_and_r_of_a_line() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0])
    assert line_fit(x, 2 * x + 1) == pytest.approx((2.0, 1.0))
    slope, r = line_fit(x, -0.5 * x)
    assert slope == pytest.approx(-0.5) and r == pytest.approx(-1.0)
    slope, r = line_fit(x, np.array([1.0, 0.0, 1.0, 0.0]))
    assert slope == pytest.approx(-0.2) and r == pytest.approx(-0.4472136)  # np.corrcoef's value
    assert line_fit(x, np.full(4, 45.0)) == (0.0, None)  # an imitator that never moves: no r
    with pytest.raises(ValueError, match="spread"):
        line_fit(np.ones(3), x[:3])
    with pytest.raises(ValueError, match="same length"):
        line_fit(x, x[:3])


def test_a_perfect_mirror_follower_has_slope_1_and_r_1_and_a_frozen_one_slope_0() -> None:
    swept = sweep(4)
    perfect = tracking(swept, mirror_posture(swept.postures), mirror=True)
    assert set(perfect) == {JOINT_NAMES[j] for j in MOVING_DOF}
    assert perfect["r_elbow"]["imitator_joint"] == "l_elbow"
    assert all(row["slope"] == 1.0 and row["r"] == 1.0 for row in perfect.values())
    # The same answers read without the mirror convention follow nothing: the right arm stays at rest.
    wrong = tracking(swept, mirror_posture(swept.postures), mirror=False)
    assert all(row["slope"] == 0.0 and row["r"] is None for row in wrong.values())
    half = swept.postures.copy()
    half[:, :] = REST_POSTURE + 0.5 * (swept.postures - REST_POSTURE)
    row = tracking(swept, mirror_posture(half), mirror=True)["r_elbow"]
    assert row["slope"] == pytest.approx(0.5) and row["r"] == pytest.approx(1.0)
    assert row["swept_deg"] == pytest.approx(np.linspace(*PAPER_RANGES_DEG[3], 4).tolist(), abs=1e-4)
    with pytest.raises(ValueError, match="answers"):
        tracking(swept, swept.postures[:-1], mirror=True)


def test_the_table_has_a_row_per_joint_and_both_paths() -> None:
    swept = sweep(3)
    rows = tracking(swept, mirror_posture(swept.postures), mirror=True)
    text = table({"batch": rows, "live": rows})
    lines = text.splitlines()
    assert lines[0] == "| twin joint | imitator joint | batch slope | batch r | live slope | live r |"
    assert len(lines) == 2 + 8 and "| r_elbow | l_elbow | 1.00 | 1.00 | 1.00 | 1.00 |" in lines
