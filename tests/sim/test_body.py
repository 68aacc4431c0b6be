"""The body protocol's robot mask (render_with_mask) on every backend: where the robot is, bit for bit render()."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import parse_scene

SIZE = 64
POSE = np.array([-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])
RIGHT_ARM_MOVED = np.array([-20.0, 40.0, 10.0, 80.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])
GREEN = (0.0, 1.0, 0.0)
BACKENDS = [
    "pybullet-icub",
    pytest.param(
        "mujoco-icub",
        marks=pytest.mark.skipif(
            importlib.util.find_spec("mujoco") is None, reason="the extra mujoco is not installed"
        ),
    ),
]


def _mask(name: str, posture: np.ndarray, *, mirror: bool = False, scene: str | None = None) -> np.ndarray:
    with make_body(
        name, Appearance(background=GREEN), Camera(size=SIZE, mirror=mirror), parse_scene(scene) if scene else None
    ) as body:
        body.set_posture(posture)
        image, mask = body.render_with_mask()
        assert np.array_equal(image, body.render())
        return mask


@pytest.mark.parametrize("name", BACKENDS)
def test_the_mask_is_where_the_robot_is_drawn(name: str) -> None:
    with make_body(name, Appearance(background=GREEN), Camera(size=SIZE)) as body:
        body.set_posture(POSE)
        image, mask = body.render_with_mask()
        assert mask.shape == (SIZE, SIZE) and mask.dtype == np.bool_
        assert np.array_equal(image, body.render())  # the same image, bit for bit
        drawn = np.any(image != np.array([0, 255, 0], dtype=np.uint8), axis=-1)
        assert np.array_equal(mask, drawn)  # the background colour is painted exactly off the robot
        assert 0.05 < mask.mean() < 0.6


@pytest.mark.parametrize("name", BACKENDS)
def test_the_mask_follows_an_arm_and_the_mirror(name: str) -> None:
    still, moved = _mask(name, POSE), _mask(name, RIGHT_ARM_MOVED)
    changed = still != moved
    assert changed.sum() > 20
    # the robot's right arm is on the image's left (the robot faces the camera) ...
    assert changed[:, : SIZE // 2].sum() > 5 * changed[:, SIZE // 2 :].sum()
    # ... and a mirror camera flips the mask with the image
    assert np.array_equal(_mask(name, POSE, mirror=True), still[:, ::-1])


@pytest.mark.parametrize("name", BACKENDS)
def test_in_a_scene_the_mask_keeps_the_frame_draw_and_drops_the_occluder(name: str) -> None:
    for scene in ("cluttered:occlusion=0.2,seed=4", "clean:background=coffee,occlusion=0.2,seed=4"):
        with make_body(name, Appearance(), Camera(size=SIZE, mirror=True), parse_scene(scene)) as body:
            body.set_posture(POSE)
            image, mask = body.render_with_mask()
            assert np.array_equal(image, body.render())  # the same noise draw
        plain = _mask(name, POSE, mirror=True)
        assert not (mask & ~plain).any() and (plain & ~mask).any()  # the occluder hides part of the robot
    rows, cols = np.nonzero(plain & ~mask)
    assert np.all(image[rows, cols] == 128)  # hidden exactly where the grey square is (no noise in this scene)


def test_a_jittered_camera_moves_the_mask() -> None:
    with make_body("pybullet-icub", Appearance(), Camera(size=SIZE), parse_scene("shift=0.05,seed=2")) as body:
        body.set_posture(REST_POSTURE)
        image, mask = body.render_with_mask()
        assert np.array_equal(image, body.render())
    assert not np.array_equal(mask, _mask("pybullet-icub", REST_POSTURE))
