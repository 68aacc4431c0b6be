"""A photo background as a wall in the world: it moves with the camera (parallax), the paste does not."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.backdrop import TILES, default_wall, texture_file, wall_texture
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene, look, parse_scene

SIZE = 128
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


def _frame(name: str, spec: str, offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, ...]:
    appearance, scene = look(parse_scene(spec))
    with make_body(name, appearance, Camera(size=SIZE, offset=offset), scene) as body:
        return body.render_with_mask()


def _translation(a: np.ndarray, b: np.ndarray, hide: np.ndarray) -> tuple[int, int]:
    """The (rows, columns) by which ``b``'s picture moved from ``a``'s: the peak of their FFT cross-correlation.

    The pixels in ``hide`` (the robot, in either frame) take the mean grey, so that only the backdrop counts.
    """
    grey = []
    for image in (a, b):
        g = image.astype(np.float64).mean(axis=-1)
        g[hide] = g[~hide].mean()
        grey.append((g - g.mean()) * np.outer(np.hanning(SIZE), np.hanning(SIZE)))
    cross = np.fft.ifft2(np.fft.fft2(grey[1]) * np.conj(np.fft.fft2(grey[0]))).real
    dy, dx = np.unravel_index(int(np.argmax(cross)), cross.shape)
    return (int((dy + SIZE // 2) % SIZE - SIZE // 2), int((dx + SIZE // 2) % SIZE - SIZE // 2))


@pytest.mark.parametrize("name", BACKENDS)
def test_a_5cm_camera_shift_moves_the_wall_but_not_the_paste(name: str) -> None:
    shift = (0.0, 0.05, 0.0)  # 5 cm to the robot's left: the picture moves to the image's right
    moved = {}
    for backdrop in ("world", "paste"):
        spec = f"clean:background=astronaut,backdrop={backdrop}"
        (a, mask_a), (b, mask_b) = _frame(name, spec), _frame(name, spec, shift)
        moved[backdrop] = _translation(a, b, mask_a | mask_b)
    # the wall is 2 m from the eye, whose view there is 2.31 m wide: 5 cm is 2.8 pixels of 128
    assert moved["world"][1] in (2, 3, 4) and abs(moved["world"][0]) <= 1
    assert moved["paste"] == (0, 0)


@pytest.mark.parametrize("name", BACKENDS)
def test_at_the_default_camera_the_wall_shows_the_paste_lit(name: str) -> None:
    (world, mask_w), (paste, mask_p) = (
        _frame(name, "clean:background=coffee"),
        _frame(name, "clean:background=coffee,backdrop=paste"),
    )
    assert np.array_equal(mask_w, mask_p)  # the robot mask excludes the wall
    off = ~mask_w
    w, p = world[off].astype(np.float64), paste[off].astype(np.float64)
    assert np.corrcoef(w.ravel(), p.ravel())[0, 1] > 0.85  # the same picture, in the same place
    assert 0.6 < w.mean() / p.mean() < 1.05  # lit by the scene's light (PyBullet: darker than the paste)
    assert np.array_equal(world[mask_w], paste[mask_w])  # the robot itself does not change


def test_the_wall_has_no_edge_under_the_largest_jitter() -> None:
    for seed in range(4):
        spec = f"clean:background=astronaut,shift=0.2,roll=30,zoom=0.5,seed={seed}"
        scene = parse_scene(spec)
        with make_body("pybullet-icub", Appearance(background=GREEN), Camera(size=64), scene) as body:
            image = body.render()
        assert not np.all(image == np.array([0, 255, 0], dtype=np.uint8), axis=-1).any(), seed


def test_the_wall_fills_the_default_view_with_its_middle_tile() -> None:
    wall = default_wall()
    tile = wall.side / TILES
    assert wall.centre[0] == pytest.approx(0.8) and tile == pytest.approx(2.346, abs=1e-3)
    assert wall.corners[0, 1] > 0 > wall.corners[1, 1]  # the image's right is the robot's left (-y)
    photo = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    texture = wall_texture(photo)
    assert texture.shape == (6, 6, 3) and np.array_equal(texture[2:4, 2:4], photo)
    assert np.array_equal(texture[1], texture[2]) and np.array_equal(texture[:, 1], texture[:, 2])  # mirrored


def test_the_texture_file_is_named_by_its_content(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(tmp_path))
    a = np.zeros((4, 4, 3), np.uint8)
    first = texture_file(a)
    assert first.is_file() and texture_file(a) == first and texture_file(a + 1) != first
    monkeypatch.setattr("mirror_imitation.fileio.writable", lambda path: False)  # as if the cache were read-only
    elsewhere = texture_file(a + 2)
    assert elsewhere.is_file() and tmp_path not in elsewhere.parents and texture_file(a) == first


def test_the_fingerprint_names_a_wall_and_keeps_every_other_scene() -> None:
    assert "backdrop" not in Scene(background="brick", backdrop="paste").fingerprint()
    assert "backdrop" not in parse_scene("room").fingerprint()  # a colour background: no wall
    assert "backdrop" not in parse_scene("clean").fingerprint()
    assert parse_scene("outdoor").fingerprint()["backdrop"] == "world-1"
    assert parse_scene("outdoor:backdrop=paste").fingerprint() == {
        k: v for k, v in parse_scene("outdoor").fingerprint().items() if k != "backdrop"
    }


def test_a_bad_backdrop_fails_in_one_line() -> None:
    with pytest.raises(ValueError, match="scene backdrop must be one of world, paste, got 'wall'") as err:
        parse_scene("clean:background=brick,backdrop=wall")
    assert "\n" not in str(err.value)
