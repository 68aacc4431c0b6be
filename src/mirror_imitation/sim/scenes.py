"""Scenes: what surrounds the robot and how the camera sees it, beyond its colour.

A :class:`Scene` is a frozen, self-validating description of one look: the
background (a colour, a photo that ships inside the scikit-image wheel by
name, or any image file), the lighting (intensity, ambient share, direction,
shadows), sensor noise, camera jitter (offset, roll, zoom), a partial
occlusion and the cover colour. :data:`SCENES` names presets (``clean`` is
the look of every run before scenes existed: white background, the
renderer's default light, nothing else); :func:`parse_scene` reads
``name[:key=value,...]`` (for example ``room:background=brick,light=0.6``).

A body renders a scene with a :class:`ScenePainter`. Everything random in a
frame (jitter, noise) is drawn from a generator seeded by the scene's
``seed`` and the posture shown, so an image stays a pure function of
(backend, appearance, camera, scene, posture): the same in any process, in
a render worker, in a study recording and in a fresh run. The occluder's
place is drawn once from the scene's seed: it stays put, like a thing in
front of the camera.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.sim.scene import Appearance, Camera, parse_color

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

RANGES: dict[str, tuple[float, float]] = {
    "light": (0.0, 2.0),
    "ambient": (0.0, 1.0),
    "light_az": (-180.0, 180.0),
    "light_el": (-90.0, 90.0),
    "noise": (0.0, 0.5),
    "shift": (0.0, 0.2),
    "roll": (0.0, 30.0),
    "zoom": (0.0, 0.5),
    "occlusion": (0.0, 0.5),
}
"""The allowed range of each numeric scene field (inclusive)."""

DEFAULT_AMBIENT = 0.6
"""PyBullet TinyRenderer's ambient coefficient; its diffuse and specular ones are below."""
DEFAULT_DIFFUSE = 0.35
DEFAULT_SPECULAR = 0.05
OCCLUDER_GREY = 128
"""The occluder's grey level (0-255)."""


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


def _read_image_file(path: str) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB; a one-line error if it is missing or not an image."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(
            f"background image file not found: {path!r} (give an existing image file or a photo name)"
        )
    try:
        with Image.open(p) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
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


def backdrop(background: str, size: int) -> np.ndarray:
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
        image = _as_rgb(_read_image_file(background.strip()))
    h, w = image.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    square = Image.fromarray(image[top : top + side, left : left + side])
    return np.asarray(square.resize((size, size), Image.Resampling.LANCZOS), dtype=np.uint8)


@dataclass(frozen=True)
class Scene:
    """One look of the world around the robot (see the module docstring); validates itself.

    Fields: ``background`` (a colour, a photo of :data:`PHOTOS` or an image
    file path; ``None``: the robot's own, white); ``color`` (the cover
    colour; ``None``: the robot's own, red unless ``--color``);
    ``light`` (intensity of all lighting, 1 = the renderer's default);
    ``ambient`` (the ambient coefficient, 0.6 by default); ``light_az`` /
    ``light_el`` (the light's direction in degrees: azimuth 0 is the
    camera's side, positive towards the robot's left; elevation up; both
    ``None``: the renderer's default); ``shadow``; ``noise`` (standard
    deviation of Gaussian sensor noise, a fraction of full scale);
    ``shift`` (camera jitter: each coordinate of eye and target moves by up
    to this many metres); ``roll`` (degrees of camera roll jitter);
    ``zoom`` (relative field-of-view jitter); ``occlusion`` (fraction of the
    image hidden by a grey square); ``seed`` (draws the jitter, noise and
    the occluder's place). The ranges are in :data:`RANGES`.
    """

    background: str | None = None
    color: str | None = None
    light: float = 1.0
    ambient: float = DEFAULT_AMBIENT
    light_az: float | None = None
    light_el: float | None = None
    shadow: bool = False
    noise: float = 0.0
    shift: float = 0.0
    roll: float = 0.0
    zoom: float = 0.0
    occlusion: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.background is not None:
            if not isinstance(self.background, str) or not self.background.strip():
                raise ValueError(
                    f"scene background must be a colour, photo name or image path, got {self.background!r}"
                )
            background_kind(self.background)
        if self.color is not None:
            if not isinstance(self.color, str):
                raise ValueError(f"scene color must be a colour name, '#rrggbb' or 'r,g,b', got {self.color!r}")
            parse_color(self.color)
        for name, (lo, hi) in RANGES.items():
            value = getattr(self, name)
            if value is None and name in ("light_az", "light_el"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"scene {name} must be a number in [{lo:g}, {hi:g}], got {value!r}")
            if not lo <= value <= hi:
                raise ValueError(f"scene {name} must be in [{lo:g}, {hi:g}], got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.shadow, bool):
            raise ValueError(f"scene shadow must be true or false, got {self.shadow!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"scene seed must be a whole number >= 0, got {self.seed!r}")

    @property
    def is_clean(self) -> bool:
        """Whether this is the clean scene: the look of every run before scenes existed."""
        return self == Scene()

    @property
    def lit_by_default(self) -> bool:
        """Whether the lighting is the renderer's default."""
        return (
            self.light == 1.0
            and self.ambient == DEFAULT_AMBIENT
            and self.light_az is None
            and self.light_el is None
            and not self.shadow
        )

    @property
    def image_background(self) -> bool:
        """Whether the background is a photo or an image file (not a colour)."""
        return self.background is not None and background_kind(self.background) != "color"

    @property
    def plain(self) -> bool:
        """Whether an appearance alone shows this scene: a colour background and no other effect."""
        return (
            not self.image_background
            and self.lit_by_default
            and self.noise == self.shift == self.roll == self.zoom == self.occlusion == 0.0
        )

    def check_files(self) -> None:
        """Check what depends on this machine: an image-file background must exist and be an image."""
        if self.background is not None and background_kind(self.background) == "file":
            _read_image_file(self.background.strip())

    def fingerprint(self) -> dict[str, Any]:
        """Everything that decides this scene's pixels, JSON-ready (an image file adds its content hash)."""
        data = asdict(self)
        if self.background is not None and background_kind(self.background) == "file":
            path = Path(self.background.strip()).expanduser()
            data["background_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        return data


SCENES: dict[str, Scene] = {
    "clean": Scene(),
    "room": Scene(
        background="#d9cdb8", light=0.8, ambient=0.5, light_az=50.0, light_el=35.0, noise=0.01, shift=0.01, roll=1.0
    ),
    "outdoor": Scene(background="grass", light=1.3, ambient=0.7, light_az=-30.0, light_el=70.0, noise=0.01),
    "cluttered": Scene(background="coffee", occlusion=0.04, noise=0.01),
    "dim": Scene(light=0.5, ambient=0.5, noise=0.03),
    "shaky": Scene(shift=0.03, roll=3.0, zoom=0.05),
}
"""Named scenes; :func:`parse_scene` takes overrides on top of them."""

_KEYS = tuple(f.name for f in fields(Scene))


def _value(key: str, text: str) -> Any:
    """A scene field's value from its text in a spec."""
    if key in ("background", "color"):
        return None if text.lower() in ("", "none", "own") else text
    if key == "shadow":
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"scene shadow must be on or off (1/0, true/false), got {text!r}")
    if key == "seed":
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"scene seed must be a whole number >= 0, got {text!r}") from None
    if key in ("light_az", "light_el") and text.lower() in ("", "none", "default"):
        return None
    try:
        return float(text)
    except ValueError:
        lo, hi = RANGES[key]
        raise ValueError(f"scene {key} must be a number in [{lo:g}, {hi:g}], got {text!r}") from None


def parse_scene(spec: str) -> Scene:
    """A scene from ``name[:key=value,...]``: a preset of :data:`SCENES` with overrides.

    ``key=value,...`` alone starts from ``clean``. A value may contain commas
    (``background=0.2,0.3,0.4``): a part without ``=`` continues the value
    before it. Machine checks (does the image file exist?) are in
    :meth:`Scene.check_files`.

    Raises:
        ValueError: an unknown scene name or key, or a value the scene rejects (one line, naming what is allowed).
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a scene is NAME[:key=value,...] with NAME one of {', '.join(SCENES)}, got {spec!r}")
    text = spec.strip()
    head, sep, rest = text.partition(":")
    if "=" in head:
        name, rest = "clean", text
    else:
        name = head.strip().lower()
        if not sep:
            rest = ""
    if name not in SCENES:
        raise ValueError(f"unknown scene {head.strip()!r}; scenes: {', '.join(SCENES)} (then :key=value,...)")
    pairs: list[list[str]] = []
    for part in rest.split(",") if rest.strip() else []:
        if "=" in part:
            key, _, value = part.partition("=")
            pairs.append([key.strip().lower(), value.strip()])
        elif pairs:
            pairs[-1][1] += "," + part.strip()
        else:
            raise ValueError(f"scene override {part!r} is not key=value; keys: {', '.join(_KEYS)}")
    changes: dict[str, Any] = {}
    for key, value in pairs:
        if key not in _KEYS:
            raise ValueError(f"unknown scene key {key!r} in {spec!r}; keys: {', '.join(_KEYS)}")
        changes[key] = _value(key, value)
    return replace(SCENES[name], **changes)


def check_scene_spec(spec: object, where: str = "scene") -> str:
    """``spec`` if it is a valid scene spec (see :func:`parse_scene`); a one-line error naming ``where`` otherwise."""
    if not isinstance(spec, str):
        raise ValueError(
            f"{where} must be a scene spec NAME[:key=value,...] (scenes: {', '.join(SCENES)}), got {spec!r}"
        )
    try:
        parse_scene(spec)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    return spec


def look(
    scene: Scene, base: Appearance = Appearance(), color: str | None = None, background: str | None = None
) -> tuple[Appearance, Scene]:
    """The appearance and scene a body shows.

    Precedence, highest first: ``color`` / ``background`` (explicit
    options), the scene's own, then ``base`` (the robot's own look). The
    appearance carries the cover colour and the background colour (``base``'s
    under a photo or file); the scene comes back with both overrides in it.
    """
    col = color if color is not None else scene.color
    back = background if background is not None else scene.background
    scene = replace(scene, color=col, background=back)
    appearance = Appearance(
        color=parse_color(col) if col is not None else base.color,
        background=parse_color(back) if back is not None and not scene.image_background else base.background,
    )
    return appearance, scene


def _light_direction(scene: Scene) -> list[float]:
    """The light's direction vector (from the robot towards the light) in the robot's root frame."""
    az, el = math.radians(scene.light_az or 0.0), math.radians(45.0 if scene.light_el is None else scene.light_el)
    return [-math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), math.sin(el)]


class ScenePainter:
    """What a body needs to render a scene: per-frame jitter and the post-processing of its image.

    ``background`` is the appearance's background colour (used when the
    scene's background is a colour).
    """

    def __init__(self, scene: Scene, camera: Camera, background: tuple[float, float, float]) -> None:
        self.scene = scene
        self.camera = camera
        size = camera.size
        self._colour = np.round(np.array(background) * 255).astype(np.uint8)
        self._backdrop = backdrop(scene.background, size) if scene.background and scene.image_background else None
        self._occluder: tuple[int, int, int, int] | None = None
        if scene.occlusion > 0:
            side = max(1, int(round(math.sqrt(scene.occlusion) * size)))
            place = np.random.default_rng([scene.seed, 0x0CC1]).uniform(0.3, 0.7, size=2) * size
            top = int(np.clip(round(place[0] - side / 2), 0, size - side))
            left = int(np.clip(round(place[1] - side / 2), 0, size - side))
            self._occluder = (top, top + side, left, left + side)

    @property
    def jitters(self) -> bool:
        """Whether the camera moves from frame to frame."""
        s = self.scene
        return s.shift > 0 or s.roll > 0 or s.zoom > 0

    def frame_rng(self, posture: np.ndarray) -> np.random.Generator:
        """The generator of one frame's randomness: seeded by the scene's seed and the posture shown."""
        digest = hashlib.sha256(
            self.scene.seed.to_bytes(8, "little") + np.ascontiguousarray(posture, dtype=np.float64).tobytes()
        ).digest()
        return np.random.default_rng(int.from_bytes(digest[:16], "little"))

    def view(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """This frame's (eye, target, up, fov_deg): the camera with the scene's jitter drawn from ``rng``."""
        s, cam = self.scene, self.camera
        draws = rng.uniform(-1.0, 1.0, size=5)
        shift = draws[:3] * s.shift
        eye = np.add(cam.eye, cam.offset) + shift
        target = np.add(cam.target, cam.offset) + shift
        forward = (target - eye) / np.linalg.norm(target - eye)
        up = np.array([0.0, 0.0, 1.0])
        angle = math.radians(draws[3] * s.roll)
        # Rodrigues: rotate up about the viewing axis.
        up = (
            up * math.cos(angle)
            + np.cross(forward, up) * math.sin(angle)
            + forward * forward.dot(up) * (1 - math.cos(angle))
        )
        fov = float(np.clip(cam.fov_deg * (1.0 + draws[4] * s.zoom), 1.0, 170.0))
        return eye, target, up, fov

    def light_arguments(self) -> dict[str, Any]:
        """The lighting arguments of PyBullet's ``getCameraImage`` (none for the default light)."""
        s = self.scene
        if s.lit_by_default:
            return {}
        # PyBullet zeroes the coefficients not given once one is, so pass all three.
        args: dict[str, Any] = {
            "lightAmbientCoeff": s.ambient * s.light,
            "lightDiffuseCoeff": DEFAULT_DIFFUSE * s.light,
            "lightSpecularCoeff": DEFAULT_SPECULAR * s.light,
        }
        if s.light_az is not None or s.light_el is not None:
            args["lightDirection"] = _light_direction(s)
        if s.shadow:
            args["shadow"] = 1
        return args

    def finish(self, image: np.ndarray, background: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The final image from a raw render and its background mask: backdrop, mirror, occluder, noise.

        ``rng`` must be the frame's generator after :meth:`view` drew from it.
        """
        out = image.copy()
        if self._backdrop is None:
            out[background] = self._colour
        else:
            out[background] = self._backdrop[background]
        if self.camera.mirror:
            out = out[:, ::-1]
        if self._occluder is not None:
            top, bottom, left, right = self._occluder
            out[top:bottom, left:right] = OCCLUDER_GREY
        if self.scene.noise > 0:
            noisy = out.astype(np.float64) + rng.standard_normal(out.shape) * (self.scene.noise * 255.0)
            out = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
        return np.ascontiguousarray(out)

    def finish_mask(self, robot: np.ndarray) -> np.ndarray:
        """The robot mask of a frame from its raw-render mask: mirrored like the image, False under the occluder."""
        out = robot[:, ::-1] if self.camera.mirror else robot.copy()
        if self._occluder is not None:
            top, bottom, left, right = self._occluder
            out[top:bottom, left:right] = False
        return np.ascontiguousarray(out)
