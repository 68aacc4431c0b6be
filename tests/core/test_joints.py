"""The paper's joints, ranges, posture validation and NMAE."""

import numpy as np
import pytest

from mirror_imitation.core.joints import (
    JOINT_NAMES,
    MOVING_DOF,
    PAPER_RANGES_DEG,
    RANGE_SPAN_DEG,
    REST_POSTURE,
    as_posture,
    mirror_posture,
    nmae_per_posture,
    nmae_percent,
    parse_posture,
    posture_from_dict,
    posture_to_dict,
)


def test_joint_names_are_the_papers_ten_in_order() -> None:
    assert JOINT_NAMES == (
        "r_shoulder_pitch",
        "r_shoulder_roll",
        "r_shoulder_yaw",
        "r_elbow",
        "r_wrist_prosup",
        "l_shoulder_pitch",
        "l_shoulder_roll",
        "l_shoulder_yaw",
        "l_elbow",
        "l_wrist_prosup",
    )
    assert list(MOVING_DOF) == [0, 1, 2, 3, 5, 6, 7, 8]


def test_paper_ranges() -> None:
    np.testing.assert_array_equal(PAPER_RANGES_DEG[0], [-94.5, 9.45])
    np.testing.assert_array_equal(PAPER_RANGES_DEG[3], [15.385, 105.8])
    np.testing.assert_array_equal(PAPER_RANGES_DEG[:5], PAPER_RANGES_DEG[5:])
    np.testing.assert_allclose(RANGE_SPAN_DEG[:5], [103.95, 160.8, 115.83, 90.415, 180.0])
    assert np.all((REST_POSTURE >= PAPER_RANGES_DEG[:, 0]) & (REST_POSTURE <= PAPER_RANGES_DEG[:, 1]))


def test_out_of_range_angles_are_clamped() -> None:
    p = as_posture([-200, 500, 0, 0, 95, 0, 0, 0, 50, 0])
    np.testing.assert_array_equal(p[:5], [-94.5, 160.8, 0, 15.385, 90.0])
    assert as_posture([-200] * 10, clamp=False)[0] == -200


@pytest.mark.parametrize(
    "bad, message",
    [
        ([1.0] * 9, "got 9 angle"),
        ([1.0] * 11, "got 11 angle"),
        ([0.0] * 4 + [np.nan] + [0.0] * 5, "non-finite angle nan for r_wrist_prosup"),
    ],
)
def test_bad_postures_say_what_is_wrong(bad: list[float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        as_posture(bad)


def test_parse_posture_and_named_access() -> None:
    p = parse_posture("0, 90, 0, 50, 0, -30, 30, 0, 45, 0")
    assert posture_to_dict(p)["r_shoulder_roll"] == 90.0
    np.testing.assert_array_equal(
        posture_from_dict({"r_shoulder_roll": 90.0, "r_elbow": 50.0}, base=np.zeros(10))[:4], [0, 90, 0, 50]
    )
    with pytest.raises(ValueError, match="10 comma-separated numbers"):
        parse_posture("1,2,x")
    with pytest.raises(ValueError, match="unknown joint"):
        posture_from_dict({"r_knee": 3.0})


def test_mirror_swaps_the_arms() -> None:
    p = np.arange(10.0)
    np.testing.assert_array_equal(mirror_posture(p), [5, 6, 7, 8, 9, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(mirror_posture(mirror_posture(np.stack([p, p + 1]))), np.stack([p, p + 1]))


def test_nmae_against_hand_computed_values() -> None:
    target = np.zeros(10)
    imitated = np.zeros(10)
    imitated[0] = 103.95 * 0.5  # half of shoulder_pitch's range: 50 % on one DoF
    imitated[9] = 18.0  # a tenth of wrist_prosup's range: 10 % on another
    assert nmae_percent(imitated, target) == pytest.approx((50 + 10) / 10)
    assert nmae_percent(imitated, target, MOVING_DOF) == pytest.approx(50 / 8)
    per = nmae_per_posture(np.stack([imitated, target]), np.stack([target, target]))
    np.testing.assert_allclose(per, [6.0, 0.0])
    with pytest.raises(ValueError, match="same shape"):
        nmae_percent(np.zeros((2, 10)), np.zeros((3, 10)))
