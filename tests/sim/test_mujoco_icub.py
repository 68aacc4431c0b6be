"""The MuJoCo body backend (mirror_imitation.sim.mujoco_icub): the contract, PyBullet's silhouettes, the extra."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from mirror_imitation.cli import main
from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.sim import BODIES, check_body, make_body
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.camera import Camera

needs_mujoco = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None,
    reason='the optional extra mujoco is not installed (pip install -e ".[mujoco]"; .ci/run installs it)',
)
GREEN = (0.0, 1.0, 0.0)
"""A background colour no part of the robot has, so that the silhouette is every other pixel."""


def _silhouette(image: np.ndarray) -> np.ndarray:
    return np.any(image != np.array([0, 255, 0], dtype=np.uint8), axis=-1)


def test_mujoco_is_registered() -> None:
    assert "mujoco-icub" in BODIES and BODIES.get("mujoco-icub").accepts.extra == "mujoco"


def test_a_missing_extra_gives_one_line_naming_it(monkeypatch: pytest.MonkeyPatch, capsys, tmp_path) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if it were not installed
    with pytest.raises(ModuleNotFoundError, match=r'pip install -e "\.\[mujoco\]"'):
        make_body("mujoco-icub")
    assert (
        main(["render", "--posture=0,90,0,50,0,0,90,0,50,0", "--body", "mujoco-icub", "--out", str(tmp_path / "a.png")])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error:") and ".[mujoco]" in err


@needs_mujoco
def test_mujoco_body_follows_the_contract() -> None:
    check_body(make_body("mujoco-icub"))


@needs_mujoco
def test_the_model_holds_the_visual_geoms_only() -> None:
    """Compiling the URDF's collision meshes was three quarters of a first model's compile, and nothing collides:
    a model that holds them again is slow in every process that makes a MuJoCo body; the images are the same."""
    from mirror_imitation.sim.mujoco_icub import VISUAL_GROUP, import_mujoco, mujoco_urdf_text

    model = import_mujoco().MjModel.from_xml_string(mujoco_urdf_text())
    assert model.ngeom == 39 and set(model.geom_group.tolist()) == {VISUAL_GROUP}


@needs_mujoco
def test_silhouettes_match_pybullet_over_50_random_postures() -> None:
    appearance, camera = Appearance(background=GREEN), Camera(mirror=True)
    mujoco_body = make_body("mujoco-icub", appearance, camera)
    pybullet_body = make_body("pybullet-icub", appearance, camera)
    rng = np.random.default_rng(11)
    ious = []
    try:
        for _ in range(50):
            posture = rng.uniform(PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1])
            mujoco_body.set_posture(posture)
            pybullet_body.set_posture(posture)
            a, b = _silhouette(mujoco_body.render()), _silhouette(pybullet_body.render())
            ious.append((a & b).sum() / (a | b).sum())
    finally:
        mujoco_body.close()
        pybullet_body.close()
    assert min(ious) >= 0.9, f"silhouette IoU min {min(ious):.3f}, mean {np.mean(ious):.3f}"


@needs_mujoco
def test_colour_background_mirror_and_view_offset() -> None:
    posture = np.array([-60.0, 90, 0, 50, 0, -30, 30, 0, 45, 0])
    blue = make_body("mujoco-icub", Appearance(color=parse_color("blue"), background=GREEN), Camera())
    red = make_body("mujoco-icub", Appearance(background=GREEN), Camera())
    mirrored = make_body("mujoco-icub", Appearance(background=GREEN), Camera(mirror=True))
    shifted = make_body("mujoco-icub", Appearance(background=GREEN), Camera(offset=(0.0, 0.1, 0.0)))
    images = {}
    for name, body in (("blue", blue), ("red", red), ("mirrored", mirrored), ("shifted", shifted)):
        body.set_posture(posture)
        images[name] = body.render()
        body.close()
    reddish = lambda im: ((im[..., 0] > 100) & (im[..., 2] < 80)).sum()  # noqa: E731
    bluish = lambda im: ((im[..., 2] > 100) & (im[..., 0] < 80)).sum()  # noqa: E731
    assert reddish(images["red"]) > 1000 and bluish(images["blue"]) > 1000
    assert bluish(images["red"]) < 50 and reddish(images["blue"]) < 50
    np.testing.assert_array_equal(images["mirrored"], images["red"][:, ::-1])
    assert not np.array_equal(_silhouette(images["shifted"]), _silhouette(images["red"]))
    assert (images["red"][0, 0] == (0, 255, 0)).all()
