"""The simulated iCub: posing, rendering, appearance, smooth movement."""

import numpy as np
import pytest

from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.pybullet_icub import PyBulletICub as Robot

POSE = [-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0]
GREEN = (0.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def robot() -> Robot:
    with Robot() as r:
        yield r


def test_starts_at_rest_and_names_its_joints(robot: Robot) -> None:
    fresh = Robot()
    np.testing.assert_array_equal(fresh.posture, REST_POSTURE)
    fresh.close()
    robot.set_posture(POSE)
    named = robot.named_posture()
    assert list(named) == list(JOINT_NAMES)
    assert named["r_shoulder_roll"] == 90.0


def test_set_posture_clamps_and_validates(robot: Robot) -> None:
    taken = robot.set_posture([-300.0] + POSE[1:])
    assert taken[0] == -94.5 and robot.posture[0] == -94.5
    with pytest.raises(ValueError, match="got 9 angle"):
        robot.set_posture(POSE[:9])
    with pytest.raises(ValueError, match="non-finite"):
        robot.set_posture([float("nan")] + POSE[1:])


def test_render_is_deterministic_across_clients(robot: Robot) -> None:
    robot.set_posture(POSE)
    a = robot.render()
    b = robot.render()
    assert a.shape == (224, 224, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    with Robot() as other:
        other.set_posture(POSE)
        np.testing.assert_array_equal(a, other.render())
    robot.set_posture(REST_POSTURE)
    assert np.any(robot.render() != a), "a different posture must give a different image"


def test_the_body_is_loaded_without_collision_shapes_but_with_every_visual(robot: Robot) -> None:
    """Reading the URDF's collision meshes was three quarters of a body's start, and nothing here collides: a body
    that loads them again is slow everywhere (every run, render worker and test); the images are the same."""
    pb, body, cid = robot._pb, robot._body, robot._client
    links = range(-1, pb.getNumJoints(body, physicsClientId=cid))
    assert sum(len(pb.getCollisionShapeData(body, link, physicsClientId=cid)) for link in links) == 0
    assert len(pb.getVisualShapeData(body, physicsClientId=cid)) == 39


def test_blue_changes_the_robot_not_the_background() -> None:
    images = {}
    for name in ("red", "blue"):
        with Robot(Appearance(color=parse_color(name), background=GREEN)) as r:
            r.set_posture(POSE)
            images[name] = r.render()
    background = np.all(images["red"] == [0, 255, 0], axis=-1)
    assert 0.5 < background.mean() < 0.95
    np.testing.assert_array_equal(images["red"][background], images["blue"][background])
    changed = np.any(images["red"] != images["blue"], axis=-1)
    assert changed.mean() > 0.03, "the cover parts must change colour"
    assert not np.any(changed & background)
    red_px, blue_px = images["red"][changed].astype(int), images["blue"][changed].astype(int)
    assert np.mean(red_px[:, 0] > red_px[:, 2]) > 0.9 and np.mean(blue_px[:, 2] > blue_px[:, 0]) > 0.9


def test_mirror_is_the_flipped_front_view() -> None:
    with Robot() as front, Robot(camera=Camera(mirror=True)) as mirror:
        front.set_posture(POSE)
        mirror.set_posture(POSE)
        np.testing.assert_array_equal(mirror.render(), front.render()[:, ::-1])


def test_camera_offset_and_background_change_the_view() -> None:
    with Robot() as a, Robot(Appearance(background=(0.2, 0.2, 0.2)), Camera(offset=(0.0, 0.1, 0.0))) as b:
        ia, ib = a.render(), b.render()
    assert np.all(ia[0, 0] == 255) and np.all(ib[0, 0] == 51)
    assert np.any(ia != ib)


def test_colours_parse_and_fail_clearly() -> None:
    assert parse_color("blue") != parse_color("red")
    assert parse_color("#ff0000") == (1.0, 0.0, 0.0)
    assert parse_color("0,0,255") == (0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="unknown colour 'purplish'.*red, blue"):
        parse_color("purplish")
    with pytest.raises(ValueError, match="3 non-negative"):
        parse_color([1.0, 2.0])


@pytest.mark.parametrize("damage", ["cut", "middle"])
def test_a_damaged_recoloured_urdf_is_written_again(tmp_path, monkeypatch, caplog, damage: str) -> None:
    """Cut short, or damaged in the middle but still ending in </robot>: rebuilt before PyBullet reads it."""
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(tmp_path))
    blue = Appearance(color=parse_color("blue"))
    with Robot(blue) as r:
        r.set_posture(POSE)
        expected = r.render()
    (urdf,) = (tmp_path / "urdf").glob("*.urdf")
    data = urdf.read_bytes()
    half = len(data) // 2
    urdf.write_bytes(data[:5000] if damage == "cut" else data[:half] + data[half + 5000 :])
    with caplog.at_level("WARNING", logger="mirror_imitation"), Robot(blue) as r:
        r.set_posture(POSE)
        np.testing.assert_array_equal(r.render(), expected)
    assert "damaged" in caplog.text and urdf.name in caplog.text
