"""The human-shaped body (mirror_imitation.sim.mujoco_humanoid): the fit, the silhouettes, the contract, the extra."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import logging

import numpy as np
import pytest

from mirror_imitation.cli import main
from mirror_imitation.core.joints import MOVING_DOF, PAPER_RANGES_DEG, REST_POSTURE
from mirror_imitation.sim import BODIES, check_body, make_body
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.humanoid_fit import FIT_BOUND_DEG, icub_directions

needs_humanoid = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("dm_control") is None,
    reason='the optional extra humanoid is not installed (pip install -e ".[humanoid]"; .ci/run installs it)',
)
T_POSE = np.array([0.0, 90.0, 0.0, 15.385, 0.0] * 2)
"""Both arms straight out to the sides."""
GOALPOST = np.array([-90.0, 90.0, 20.0, 90.0, 0.0] * 2)
"""Both upper arms out to the sides, the elbows bent so that the forearms point up."""
ARMS_DOWN = np.array([0.0, 0.0, 0.0, 15.385, 0.0] * 2)


def _random_postures(n: int, seed: int) -> np.ndarray:
    """``n`` postures uniform in the paper's ranges of the moving joints (the wrists at 0, as babbling keeps them)."""
    out = np.zeros((n, 10))
    out[:, MOVING_DOF] = np.random.default_rng(seed).uniform(
        PAPER_RANGES_DEG[MOVING_DOF, 0], PAPER_RANGES_DEG[MOVING_DOF, 1], size=(n, len(MOVING_DOF))
    )
    return out


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def test_the_humanoid_is_registered_under_its_extra() -> None:
    assert "mujoco-humanoid" in BODIES and BODIES.get("mujoco-humanoid").accepts.extra == "humanoid"


def test_a_missing_extra_gives_one_line_naming_it(monkeypatch: pytest.MonkeyPatch, capsys, tmp_path) -> None:
    real = importlib.metadata.distribution

    def distribution(name: str) -> importlib.metadata.Distribution:
        if name == "dm-control":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)  # as if dm-control were not installed
    with pytest.raises(ModuleNotFoundError, match=r'pip install -e "\.\[humanoid\]"'):
        make_body("mujoco-humanoid")
    argv = [
        "render",
        "--posture=0,90,0,50,0,0,90,0,50,0",
        "--body",
        "mujoco-humanoid",
        "--out",
        str(tmp_path / "a.png"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error:") and ".[humanoid]" in err


def test_an_unknown_twin_body_is_one_error_line(capsys, tmp_path) -> None:
    assert main(["run", "--twin-body", "mujoco-person", "--out", str(tmp_path / "r"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error:") and "mujoco-humanoid" in err


@needs_humanoid
def test_the_humanoid_follows_the_contract() -> None:
    check_body(make_body("mujoco-humanoid"))


@needs_humanoid
def test_the_fit_errs_under_the_bound_on_200_random_postures_and_mujoco_poses_what_it_fitted() -> None:
    from mirror_imitation.sim.mujoco_humanoid import fit_errors

    postures = _random_postures(200, seed=23)
    errors = fit_errors(postures)
    assert errors.shape == (200,) and errors.max() < FIT_BOUND_DEG
    body = make_body("mujoco-humanoid")
    try:
        upper, fore = icub_directions(postures[:25])
        for i, posture in enumerate(postures[:25]):
            body.set_posture(posture)
            assert body.fit_error == pytest.approx(errors[i], abs=1e-6)
            posed = body.arm_directions()  # from MuJoCo's own kinematics: (arm, segment, xyz)
            assert _angles_deg(posed[:, 0], upper[i]).max() < 0.01
            assert _angles_deg(posed[:, 1], fore[i]).max() < 0.01
        assert body.over_bound == 0
    finally:
        body.close()


@needs_humanoid
def test_within_the_models_own_shoulder_limits_a_posture_out_of_reach_is_warned_and_counted(caplog) -> None:
    from mirror_imitation.sim.humanoid_fit import fit_postures
    from mirror_imitation.sim.mujoco_humanoid import MujocoHumanoid, geometry

    class Limited(MujocoHumanoid):
        shoulder_limits = True

    postures = np.vstack([REST_POSTURE, _random_postures(40, seed=5)])  # a new body takes the rest pose first
    errors = fit_postures(geometry()[0], postures, shoulder_limits=True)[1]
    out_of_reach = int((errors > FIT_BOUND_DEG).sum())
    assert 0 < out_of_reach < len(postures)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation.sim.mujoco_humanoid"):
        body = Limited()
        try:
            for posture, error in zip(postures[1:], errors[1:], strict=True):
                body.set_posture(posture)
                assert body.fit_error == pytest.approx(error, abs=1e-6)  # each posture states its fit error
            assert body.over_bound == out_of_reach
        finally:
            body.close()
    warned = [r for r in caplog.records if "cannot take posture" in r.getMessage()]
    assert len(warned) == out_of_reach


def _mask(body: object, posture: np.ndarray) -> np.ndarray:
    body.set_posture(posture)  # type: ignore[attr-defined]
    return body.render_with_mask()[1]  # type: ignore[attr-defined]


def _columns(mask: np.ndarray) -> np.ndarray:
    return np.flatnonzero(mask.any(axis=0))


@needs_humanoid
def test_the_t_pose_and_a_bent_elbow_give_the_expected_silhouettes() -> None:
    body = make_body("mujoco-humanoid")
    try:
        down, t_pose, goalpost = (_mask(body, p) for p in (ARMS_DOWN, T_POSE, GOALPOST))
    finally:
        body.close()
    size = down.shape[1]
    width = {k: np.ptp(_columns(m)) for k, m in (("down", down), ("t", t_pose), ("goal", goalpost))}
    assert width["t"] > 0.8 * size and width["t"] > 2 * width["down"]  # the arms straight out, far to the sides
    assert width["down"] < width["goal"] < width["t"]  # the forearms up: narrower than the T-pose
    rows = np.flatnonzero(down.any(axis=1))
    head_top = rows.min()
    centre = size / 2
    sides = np.abs(np.arange(size) - centre) > 0.25 * size  # columns beside the head and the trunk
    top_beside = {k: np.flatnonzero(m[:, sides].any(axis=1)).min() for k, m in (("t", t_pose), ("goal", goalpost))}
    assert top_beside["goal"] < head_top < top_beside["t"]  # the hands above the head only with the elbows bent
    # the T-pose's arms are a horizontal band: at the far sides, the mask is a few rows high
    far = np.abs(np.arange(size) - centre) > 0.35 * size
    band = np.flatnonzero(t_pose[:, far].any(axis=1))
    assert 0 < np.ptp(band) < 0.08 * size


@needs_humanoid
def test_its_right_arm_takes_the_icubs_right_arm_angles_as_the_icub_shows_them() -> None:
    """The mirror convention: raise only the right arm; both bodies show it on the same side of the image."""
    raised = REST_POSTURE.copy()
    raised[:5] = GOALPOST[:5]
    sides = []
    for name in ("mujoco-humanoid", "pybullet-icub"):
        body = make_body(name)
        try:
            mask = _mask(body, raised)
        finally:
            body.close()
        top = mask[: int(np.flatnonzero(mask.any(axis=1)).min() + 0.15 * len(mask))]  # the rows of the raised hand
        cols = np.flatnonzero(top.any(axis=0))
        sides.append(np.sign(cols.mean() - len(mask) / 2))
    assert sides[0] == sides[1] != 0


@needs_humanoid
def test_renders_are_deterministic_and_coloured_by_the_appearance() -> None:
    posture = _random_postures(1, seed=3)[0]
    first, again = make_body("mujoco-humanoid"), make_body("mujoco-humanoid")
    blue = make_body("mujoco-humanoid", Appearance(color=parse_color("blue")))
    try:
        images = []
        for body in (first, first, again, blue):
            body.set_posture(posture)
            images.append(body.render())
        np.testing.assert_array_equal(images[0], images[1])
        np.testing.assert_array_equal(images[0], images[2])
        figure = first.render_with_mask()[1]
        skin, coloured = images[0][figure].mean(axis=0), images[3][figure].mean(axis=0)
        assert skin[0] > skin[2] + 40  # the robot's own red shows the humanoid's own skin tone
        assert coloured[2] > coloured[0] + 40  # --color blue recolours it
    finally:
        for body in (first, again, blue):
            body.close()


@needs_humanoid
def test_the_camera_frames_it_as_the_icub_is_framed() -> None:
    postures = _random_postures(8, seed=9)
    shares = {}
    for name in ("mujoco-humanoid", "pybullet-icub"):
        body = make_body(name, camera=Camera(mirror=True))
        try:
            shares[name] = np.mean([_mask(body, p).mean() for p in postures])
        finally:
            body.close()
    assert 0.7 < shares["mujoco-humanoid"] / shares["pybullet-icub"] < 1.3


@needs_humanoid
def test_a_photo_wall_stands_behind_it_as_behind_the_icub_in_its_own_colours() -> None:
    """The wall is moved and scaled with the camera, so both bodies see the same photo; recolouring the
    humanoid leaves the wall alone."""
    from mirror_imitation.sim.scene import look, parse_scene

    appearance, scene = look(parse_scene("clean:background=brick"), color="blue")
    images, masks = [], []
    for name in ("mujoco-icub", "mujoco-humanoid"):
        body = make_body(name, appearance, Camera(), scene)
        try:
            body.set_posture(ARMS_DOWN)
            image, mask = body.render_with_mask()
        finally:
            body.close()
        images.append(image.astype(np.int16))
        masks.append(mask)
    wall = ~(masks[0] | masks[1])
    assert wall.mean() > 0.6
    assert np.abs(images[0][wall] - images[1][wall]).mean() < 12  # the same bricks, not tinted blue
    blue_body = images[1][masks[1]].mean(axis=0)
    assert blue_body[2] > blue_body[0] + 40
