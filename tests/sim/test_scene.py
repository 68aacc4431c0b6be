"""Scenes: parsing and its errors, the clean scene's pixels, determinism, and where each field changes pixels."""

import functools
import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.backdrop import PHOTOS, background_image
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.pybullet_icub import PyBulletICub
from mirror_imitation.sim.scene import SCENES, Scene, look, parse_scene

POSE = np.array([-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])
OTHER = np.array([-20.0, 40.0, 10.0, 80.0, 0.0, -70.0, 120.0, 20.0, 30.0, 0.0])
SIZE = 64
GREEN = "#00ff00"


def _render_fresh(
    spec: str | Scene, posture: np.ndarray = POSE, *, mirror: bool = False, size: int = SIZE
) -> np.ndarray:
    """``spec``'s image of ``posture``, rendered by a body made for it."""
    scene = parse_scene(spec) if isinstance(spec, str) else spec
    appearance, scene = look(scene)
    with make_body("pybullet-icub", appearance, Camera(size=size, mirror=mirror), scene) as body:
        body.set_posture(posture)
        return body.render()


@functools.cache
def _rendered(scene: Scene, posture: tuple[float, ...], mirror: bool, size: int) -> np.ndarray:
    return _render_fresh(scene, np.array(posture), mirror=mirror, size=size)


def _render(spec: str | Scene, posture: np.ndarray = POSE, *, mirror: bool = False, size: int = SIZE) -> np.ndarray:
    """``spec``'s image of ``posture``, rendered once for the module: an image is a pure function of the scene, the
    posture and the camera (which :func:`test_a_scene_is_deterministic_and_its_randomness_follows_the_posture`
    checks with bodies of their own), so the tests that compare against the clean scene share its renders."""
    scene = parse_scene(spec) if isinstance(spec, str) else spec
    return _rendered(scene, tuple(float(v) for v in posture), mirror, size).copy()


@pytest.fixture(scope="module")
def robot_mask() -> np.ndarray:
    """Where the robot is in the default view of POSE: every pixel that is not the pure green background."""
    image = _render(f"clean:background={GREEN}")
    return ~np.all(image == np.array([0, 255, 0], dtype=np.uint8), axis=-1)


def test_presets_and_overrides_parse() -> None:
    assert parse_scene("clean") == Scene() and Scene().is_clean and Scene().plain
    assert set(SCENES) >= {"clean", "room", "outdoor"}
    s = parse_scene("room:background=brick,light=0.6,noise=0.02")
    assert (s.background, s.light, s.noise) == ("brick", 0.6, 0.02)
    assert s.roll == SCENES["room"].roll  # the rest of the preset stays
    assert parse_scene("noise=0.1") == Scene(noise=0.1)  # overrides alone start from clean
    assert parse_scene("clean:background=0.2,0.3,0.4,light=0.5").background == "0.2,0.3,0.4"
    assert parse_scene("clean:shadow=on,seed=3") == Scene(shadow=True, seed=3)
    assert not parse_scene("clean:seed=1").is_clean and parse_scene("clean:seed=1").plain


@pytest.mark.parametrize(
    "spec, message",
    [
        ("kitchen", r"unknown scene 'kitchen'; scenes: clean, cluttered, dim, outdoor, room, shaky"),
        ("room:glow=1", r"unknown scene key 'glow'.*keys: background, color, light"),
        ("room:background=lava", r"unknown background 'lava'.*brick.*path of an image file"),
        ("room:light=5", r"scene light must be in \[0, 2\], got 5"),
        ("room:light=bright", r"scene light must be a number in \[0, 2\]"),
        ("room:ambient=-0.1", r"scene ambient must be in \[0, 1\]"),
        ("room:noise=0.9", r"scene noise must be in \[0, 0.5\]"),
        ("room:color=mauve", "unknown colour 'mauve'"),
        ("room:seed=-1", "scene seed must be a whole number >= 0"),
        ("room:shadow=maybe", "scene shadow must be on or off"),
        ("room:brick", "is not key=value"),
        ("", "a scene is NAME"),
    ],
)
def test_bad_scenes_fail_in_one_line_naming_what_is_allowed(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        parse_scene(spec)
    assert "\n" not in str(err.value)


def test_a_background_file_must_exist_and_be_an_image(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="background image file not found"):
        parse_scene(f"clean:background={tmp_path / 'none.png'}").check_files()
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(ValueError, match="is not an image"):
        parse_scene(f"clean:background={bad}").check_files()


def test_every_listed_photo_loads_offline_at_the_camera_size() -> None:
    for name in PHOTOS:
        image = background_image(name, 32)
        assert image.shape == (32, 32, 3) and image.dtype == np.uint8, name


def test_an_image_file_background_is_cropped_and_resized(tmp_path: Path) -> None:
    from PIL import Image

    stripes = np.zeros((40, 80, 3), dtype=np.uint8)
    stripes[:, 40:] = 255
    Image.fromarray(stripes).save(tmp_path / "wall.png")
    image = _render(f"clean:background={tmp_path / 'wall.png'},backdrop=paste")
    assert image[0, 0].tolist() == [0, 0, 0] and image[0, -1].tolist() == [255, 255, 255]
    wall = _render(f"clean:background={tmp_path / 'wall.png'}")  # a lit wall: the white half is shaded
    assert wall[0, 0].tolist() == [0, 0, 0] and 150 < wall[0, -1].min() < 255


def test_the_clean_scene_is_todays_look() -> None:
    for mirror in (False, True):
        with PyBulletICub(Appearance(), Camera(size=SIZE, mirror=mirror)) as plain:
            plain.set_posture(POSE)
            expected = plain.render()
        assert np.array_equal(_render("clean", mirror=mirror), expected)
    twin = Appearance(color=parse_color("red"), background=parse_color("white"))
    appearance, scene = look(Scene(), twin)
    assert appearance == twin and scene.plain


@pytest.mark.parametrize("spec", ["room", "outdoor", "cluttered", "dim", "shaky"])
def test_a_scene_is_deterministic_and_its_randomness_follows_the_posture(spec: str) -> None:
    first = _render(spec)
    assert np.array_equal(first, _render_fresh(spec))  # another body, the same pixels
    assert not np.array_equal(first, _render("clean"))
    assert not np.array_equal(_render(spec, OTHER), _render("clean", OTHER))


def test_the_seed_draws_noise_jitter_and_the_occluder() -> None:
    for spec in ("noise=0.05", "shift=0.03,roll=3,zoom=0.05", "occlusion=0.1"):
        assert not np.array_equal(_render(f"{spec},seed=0"), _render(f"{spec},seed=1")), spec
    noisy = parse_scene("noise=0.05")
    a, b = _render(noisy, POSE), _render(noisy, OTHER)
    background = np.all(_render("clean", POSE) == 255, axis=-1) & np.all(_render("clean", OTHER) == 255, axis=-1)
    assert not np.array_equal(a[background], b[background])  # fresh noise for another posture


def _changed(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.any(image != reference, axis=-1)


def test_the_background_changes_only_pixels_off_the_robot(robot_mask: np.ndarray) -> None:
    clean = _render("clean")
    for background in ("brick", "astronaut", "blue"):
        changed = _changed(_render(f"clean:background={background}"), clean)
        assert changed.any() and not (changed & robot_mask).any(), background
        assert changed.mean() > 0.5 * (~robot_mask).mean(), background


def test_the_cover_colour_changes_only_pixels_on_the_robot(robot_mask: np.ndarray) -> None:
    clean = _render("clean")
    changed = _changed(_render("clean:color=blue"), clean)
    assert changed.any() and not (changed & ~robot_mask).any()
    # on a photo background too: the colour moves robot pixels only
    brick = _render("clean:background=brick")
    changed = _changed(_render("clean:background=brick,color=blue"), brick)
    assert changed.any() and not (changed & ~robot_mask).any()


@pytest.mark.parametrize("spec", ["light=0.5", "ambient=0.9", "light_az=80,light_el=10", "light=1.5,shadow=on"])
def test_lighting_changes_only_the_robot(spec: str, robot_mask: np.ndarray) -> None:
    changed = _changed(_render(f"clean:{spec}"), _render("clean"))
    assert changed.any() and not (changed & ~robot_mask).any()


def test_dimmer_light_darkens_the_robot(robot_mask: np.ndarray) -> None:
    levels = [_render(f"clean:light={v}")[robot_mask].mean() for v in (0.4, 1.0, 1.6)]
    assert levels[0] < levels[1] < levels[2]


def test_occlusion_changes_one_grey_square_only() -> None:
    image, clean = _render("clean:occlusion=0.1"), _render("clean")
    changed = _changed(image, clean)
    rows, cols = np.nonzero(changed)
    box = image[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    assert np.all(box == 128)
    assert box.shape[0] * box.shape[1] == pytest.approx(0.1 * SIZE * SIZE, rel=0.1)


def test_noise_changes_pixels_everywhere_by_about_its_size() -> None:
    grey = "clean:background=#808080"  # no clipping at 0 or 255
    diff = _render(f"{grey},noise=0.02").astype(float) - _render(grey)
    assert np.mean(diff != 0) > 0.6 and np.std(diff) == pytest.approx(0.02 * 255, rel=0.1)


def test_jitter_moves_the_robot_but_keeps_the_background() -> None:
    for spec in ("shift=0.05", "roll=5", "zoom=0.2"):
        image = _render(f"clean:{spec}")
        assert not np.array_equal(image, _render("clean")), spec
        assert np.all(image[0, 0] == 255) and np.all(image[-1, -1] == 255), spec  # the corners stay background


def test_the_mirror_flips_the_whole_scene() -> None:
    spec = "clean:background=brick,light=0.7"
    assert np.array_equal(_render(spec, mirror=True), _render(spec)[:, ::-1])


def test_a_backend_without_scenes_refuses_a_scene_it_cannot_show() -> None:
    from mirror_imitation.sim import BODIES

    BODIES.register("plain-test-body", lambda appearance, camera: PyBulletICub(appearance, camera))
    try:
        with pytest.raises(ValueError, match="does not render scenes"):
            make_body("plain-test-body", Appearance(), Camera(size=SIZE), parse_scene("noise=0.1"))
        body = make_body("plain-test-body", Appearance(), Camera(size=SIZE), parse_scene("clean:background=blue"))
        body.close()
    finally:
        BODIES.unregister("plain-test-body")


def test_look_precedence_options_over_scene_over_base() -> None:
    base = Appearance(color=parse_color("green"), background=parse_color("white"))
    appearance, scene = look(parse_scene("clean:color=blue,background=black"), base)
    assert appearance == Appearance(color=parse_color("blue"), background=parse_color("black"))
    appearance, _ = look(parse_scene("clean:color=blue"), base, color="yellow")
    assert appearance.color == parse_color("yellow")
    appearance, scene = look(parse_scene("outdoor"), base)
    assert appearance.background == base.background and scene.image_background
    _, scene = look(parse_scene("outdoor"), base, background="black")
    assert scene.plain is False and not scene.image_background
    assert replace(scene, noise=0.0, light=1.0, ambient=0.6, light_az=None, light_el=None).plain


def test_mujoco_shows_backgrounds_noise_and_occlusion_and_refuses_light_and_jitter() -> None:
    if importlib.util.find_spec("mujoco") is None:  # not importorskip: MuJoCo must be imported after MUJOCO_GL is set
        pytest.skip("the mujoco extra is not installed")
    from mirror_imitation.sim.mujoco_icub import MujocoICub

    camera = Camera(size=SIZE)
    with pytest.raises(ValueError, match="mujoco-icub renders a scene's background"):
        MujocoICub(Appearance(), camera, parse_scene("clean:light=0.5"))
    with (
        MujocoICub(Appearance(), camera) as plain,
        MujocoICub(
            Appearance(), camera, parse_scene("outdoor:light=1,ambient=0.6,light_az=none,light_el=none")
        ) as scene,
    ):
        plain.set_posture(POSE)
        scene.set_posture(POSE)
        a, b = plain.render(), scene.render()
        assert not np.array_equal(a, b) and np.array_equal(b, scene.render())


def test_twin_look_lets_options_at_their_defaults_give_way_to_the_scene() -> None:
    from mirror_imitation.sim.scene import TWIN_BACKGROUND, TWIN_COLOR, twin_look

    scene = parse_scene("clean:color=blue,background=black")
    appearance, _ = twin_look(scene, TWIN_COLOR, TWIN_BACKGROUND)  # defaults: the scene's own win
    assert appearance == Appearance(color=parse_color("blue"), background=parse_color("black"))
    appearance, _ = twin_look(scene, "yellow", "green")  # options: they win
    assert appearance == Appearance(color=parse_color("yellow"), background=parse_color("green"))
    appearance, seen = twin_look(parse_scene("clean"), TWIN_COLOR, "brick")  # a photo: the robot's own white under it
    assert appearance.background == Appearance().background and seen.background == "brick"
    assert twin_look(parse_scene("clean"))[0].background == (1.0, 1.0, 1.0), "the mirror's white, not the grey 'white'"
    assert seen.world_backdrop


def test_the_named_scenes_are_a_registry_with_docs() -> None:
    assert all(SCENES.get(name).doc for name in SCENES.names())
    SCENES.register("lab", Scene(background="#808080", noise=0.02), doc="a grey lab wall")
    try:
        assert parse_scene("lab:light=0.7") == Scene(background="#808080", noise=0.02, light=0.7)
    finally:
        SCENES.unregister("lab")
    with pytest.raises(ValueError, match="unknown scene 'lab'"):
        parse_scene("lab")
