"""A photo background as a wall in the simulated world, so that the camera sees it with parallax.

A scene's photo or image-file background is, by default (``backdrop=world``),
a textured square wall behind the robot: the plane ``x = WALL_X`` (the robot
faces -x, so the camera looks at the wall over the robot's shoulders),
facing the camera. Its middle third is the photo exactly as the image-space
paste shows it (``backdrop=paste``, :func:`background_image`):
it fills the default camera's view of the plane. The outer tiles are the
photo mirrored about its edges, so camera jitter (up to 0.2 m of shift, 30°
of roll, 50% of zoom) and camera offsets of up to about a metre never show
the wall's edge. The wall is lit like the robot (a real camera sees a lit
wall): under the renderer's default light it shows about 0.77 of the
photo's brightness in PyBullet and about all of it under MuJoCo's head
light, and the scene's ``light`` keys shade it too.

A colour background stays what it was, the colour of every pixel where
nothing is drawn: a uniform colour shows no parallax, and a plain scene (a
colour and nothing else) must keep its pixels.

The texture is written once into the cache, named by its content
(``backdrops/<sha256>.png``), for the renderers that load textures from
files.

What a background names (:func:`background_kind`: a colour, a photo of
:data:`PHOTOS` that ships inside the scikit-image wheel, or an image file)
and its picture (:func:`background_image`) are here too.
"""

from __future__ import annotations

import hashlib
import io
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.sim.appearance import parse_color
from mirror_imitation.sim.camera import Camera

PHOTOS: tuple[str, ...] = (
    "astronaut",
    "brick",
    "camera",
    "cat",
    "chelsea",
    "coffee",
    "coins",
    "grass",
    "gravel",
    "hubble_deep_field",
    "immunohistochemistry",
    "moon",
    "page",
    "retina",
    "rocket",
    "text",
)
"""Photos of ``skimage.data`` usable as backgrounds by name (all ship inside the scikit-image wheel)."""

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
"""File name endings that mark a background as an image file rather than a colour or photo name."""

WALL_X = 0.8
"""The wall's distance behind the robot's root (metres along +x): 2 m from the default camera's eye."""
TILES = 3
"""The wall is TILES x TILES photo squares: the photo in the middle, mirrored copies around it."""
MAX_TILE = 512
"""The largest side (pixels) of one tile of the texture; a camera larger than this samples it coarser."""
WALL_VERSION = 1
"""Changes whenever the wall's geometry or texture changes, so that recordings made before are not reused."""


@dataclass(frozen=True)
class Wall:
    """The wall's square in the world: the centre (metres) and its side (metres)."""

    centre: tuple[float, float, float]
    side: float

    @property
    def corners(self) -> np.ndarray:
        """The four corners (4, 3) as the camera sees them: top left, top right, bottom right, bottom left.

        The default camera looks along +x with z up, so the image's right is -y.
        """
        x, y, z = self.centre
        h = self.side / 2
        return np.array([[x, y + h, z + h], [x, y - h, z + h], [x, y - h, z - h], [x, y + h, z - h]])


def default_wall(camera: Camera = Camera()) -> Wall:
    """The wall whose middle tile fills ``camera``'s view of the plane ``x = WALL_X`` (the top and bottom rays).

    The wall belongs to the world, so bodies build it from the default camera,
    not from their own: an offset or jittered camera then sees it move.
    """
    eye, target = np.asarray(camera.eye, float), np.asarray(camera.target, float)
    forward = target - eye
    pitch = math.atan2(forward[2], math.hypot(forward[0], forward[1]))
    half = math.radians(camera.fov_deg) / 2
    distance = WALL_X - eye[0]
    top = eye[2] + distance * math.tan(pitch + half)
    bottom = eye[2] + distance * math.tan(pitch - half)
    tile = top - bottom
    return Wall(centre=(WALL_X, float(eye[1]), float((top + bottom) / 2)), side=TILES * tile)


def wall_texture(tile: np.ndarray) -> np.ndarray:
    """The wall's texture from its middle tile (the photo as pasted): TILES x TILES, mirrored about the edges."""
    pad = (TILES // 2) * tile.shape[0]
    return np.ascontiguousarray(np.pad(tile, ((pad, pad), (pad, pad), (0, 0)), mode="symmetric"))


def texture_file(texture: np.ndarray) -> Path:
    """The texture as a PNG file in the cache, named by its content; written once (atomically).

    A cache that cannot be written (read-only) gives the system's temporary folder instead.
    """
    from PIL import Image

    digest = hashlib.sha256(repr(texture.shape).encode() + texture.tobytes()).hexdigest()[:20]
    folder = fileio.cache_dir() / "backdrops"
    if not (folder / f"{digest}.png").is_file() and not fileio.writable(folder):
        folder = Path(tempfile.gettempdir()) / "mirror-imitation-backdrops"
    path = folder / f"{digest}.png"
    if not path.is_file():
        buffer = io.BytesIO()
        Image.fromarray(texture).save(buffer, format="PNG")
        fileio.write_bytes(path, buffer.getvalue())
    return path


def tile_size(camera: Camera) -> int:
    """The side (pixels) of the texture's middle tile for ``camera``: its size, at most :data:`MAX_TILE`."""
    return min(camera.size, MAX_TILE)


def background_kind(background: str) -> str:
    """What a background names: ``"color"``, ``"photo"`` (in :data:`PHOTOS`) or ``"file"``; a one-line error otherwise."""
    text = background.strip()
    if text.lower() in PHOTOS:
        return "photo"
    try:
        parse_color(text)
        return "color"
    except ValueError:
        pass
    if "/" in text or "\\" in text or text.lower().endswith(IMAGE_SUFFIXES):
        return "file"
    raise ValueError(
        f"unknown background {background!r}: give a colour (red, blue, ..., '#rrggbb'), "
        f"a photo ({', '.join(PHOTOS)}) or the path of an image file"
    )


def read_image_file(path: str) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB; a one-line error if it is missing or not an image."""
    from PIL import UnidentifiedImageError

    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(
            f"background image file not found: {path!r} (give an existing image file or a photo name)"
        )
    try:
        with fileio.open_image(p) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except fileio.ImageTooLarge:
        raise
    except (UnidentifiedImageError, OSError, ValueError) as err:
        raise ValueError(f"background file {path!r} is not an image PIL can read ({err.__class__.__name__})") from err


def _as_rgb(image: np.ndarray) -> np.ndarray:
    """Any 2-D (grey or boolean) or 3-D (RGB or RGBA) image as (H, W, 3) uint8."""
    a = np.asarray(image)
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8:
        a = np.clip(np.round(a * (255.0 if a.max() <= 1.0 else 1.0)), 0, 255).astype(np.uint8)
    if a.ndim == 2:
        a = np.stack([a] * 3, axis=-1)
    return np.ascontiguousarray(a[:, :, :3])


def background_image(background: str, size: int) -> np.ndarray:
    """The background photo or image file as a (size, size, 3) uint8 image: centre square, resized.

    Raises:
        ValueError: ``background`` is a colour, or a file that is not an image.
        FileNotFoundError: the image file does not exist.
    """
    from PIL import Image

    kind = background_kind(background)
    if kind == "color":
        raise ValueError(f"background {background!r} is a colour, not an image")
    if kind == "photo":
        import skimage.data

        image = _as_rgb(getattr(skimage.data, background.strip().lower())())
    else:
        image = _as_rgb(read_image_file(background.strip()))
    h, w = image.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    square = Image.fromarray(image[top : top + side, left : left + side])
    return np.asarray(square.resize((size, size), Image.Resampling.LANCZOS), dtype=np.uint8)
