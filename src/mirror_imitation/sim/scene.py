"""Scenes: what surrounds the robot and how the camera sees it, beyond its colour.

A :class:`Scene` is a frozen, self-validating description of one look: the
background (a colour, a photo that ships inside the scikit-image wheel by
name, or any image file), the lighting (intensity, ambient share, direction,
shadows), sensor noise, camera jitter (offset, roll, zoom), a partial
occlusion, the cover colour and where a photo background is: a wall in the
world (``backdrop=world``, the default: see :mod:`mirror_imitation.sim.backdrop`)
or pasted in image space (``backdrop=paste``). :data:`SCENES` names presets (``clean`` is
the look of every run before scenes existed: white background, the
renderer's default light, nothing else); :func:`parse_scene` reads
``name[:key=value,...]`` (for example ``room:background=brick,light=0.6``).

The precedence of colour and background (explicit options, then the
scene's own, then the robot's own look) is decided here, by :func:`look`
and, for the twin's options, :func:`twin_look`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from mirror_imitation.registry import Registry
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.backdrop import WALL_VERSION, background_kind, read_image_file

TWIN_COLOR = "red"
"""The twin's cover colour when no option names one (the robot's own)."""
TWIN_BACKGROUND = "white"
"""The twin's background when no option names one: the mirror's own white (255), as the learner sees itself.

(The colour *named* ``white``, 0.9, is a light grey; until recording format 2 the twin stood on that grey,
230, while the mirror showed 255, so the clean twin differed from the clean mirror in every pixel
around it.)"""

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

BACKDROPS: tuple[str, ...] = ("world", "paste")
"""Where a photo background is: a wall in the world (moves with the camera) or pasted in image space."""

DEFAULT_AMBIENT = 0.6
"""PyBullet TinyRenderer's ambient coefficient; its diffuse and specular ones are below."""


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
    the occluder's place); ``backdrop`` (a photo or image-file background is
    a wall in the world, ``"world"``, or pasted in image space, ``"paste"``;
    one of :data:`BACKDROPS`). The ranges are in :data:`RANGES`.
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
    backdrop: str = "world"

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
        if self.backdrop not in BACKDROPS:
            raise ValueError(f"scene backdrop must be one of {', '.join(BACKDROPS)}, got {self.backdrop!r}")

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
    def world_backdrop(self) -> bool:
        """Whether the background is a wall in the simulated world (a photo or image file, ``backdrop=world``)."""
        return self.backdrop == "world" and self.image_background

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
            read_image_file(self.background.strip())

    def fingerprint(self) -> dict[str, Any]:
        """Everything that decides this scene's pixels, JSON-ready (an image file adds its content hash).

        ``backdrop`` is in it only for a wall in the world (with the wall's
        version): every other scene renders as before backdrops existed and
        keeps its fingerprint.
        """
        data = asdict(self)
        if self.world_backdrop:
            data["backdrop"] = f"world-{WALL_VERSION}"
        else:
            del data["backdrop"]
        if self.background is not None and background_kind(self.background) == "file":
            path = Path(self.background.strip()).expanduser()
            data["background_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        return data


SCENES: Registry[Scene] = Registry("scene", "mirror_imitation.scenes")
"""The named scenes a spec ``name[:key=value,...]`` starts from (a package adds one through the
entry-point group ``mirror_imitation.scenes``)."""
SCENES.register("clean", Scene(), doc="the paper's look: a plain background; no lighting, noise, jitter or occlusion")
SCENES.register(
    "room",
    Scene(background="#d9cdb8", light=0.8, ambient=0.5, light_az=50.0, light_el=35.0, noise=0.01, shift=0.01, roll=1.0),
    doc="a beige wall, a lamp to the side, a little sensor noise and camera shake",
)
SCENES.register(
    "outdoor",
    Scene(background="grass", light=1.3, ambient=0.7, light_az=-30.0, light_el=70.0, noise=0.01),
    doc="a grass photo behind the robot, bright light from above",
)
SCENES.register(
    "cluttered", Scene(background="coffee", occlusion=0.04, noise=0.01), doc="a busy photo behind it, small occluders"
)
SCENES.register("dim", Scene(light=0.5, ambient=0.5, noise=0.03), doc="low light and more sensor noise")
SCENES.register("shaky", Scene(shift=0.03, roll=3.0, zoom=0.05), doc="the camera shifts, rolls and zooms a little")

_KEYS = tuple(f.name for f in fields(Scene))


def _value(key: str, text: str) -> Any:
    """A scene field's value from its text in a spec."""
    if key in ("background", "color"):
        return None if text.lower() in ("", "none", "own") else text
    if key == "backdrop":
        return text.lower()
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


def twin_look(scene: Scene, color: str = TWIN_COLOR, background: str = TWIN_BACKGROUND) -> tuple[Appearance, Scene]:
    """The appearance and scene of the twin given the ``color`` and ``background`` options (``run``, ``render``).

    An option other than its default (:data:`TWIN_COLOR`, :data:`TWIN_BACKGROUND`)
    wins over the scene's own (see :func:`look`); an option at its default
    gives way to the scene. The robot's own look under the scene is the
    options' colours: ``color``, and ``background`` if it is a colour other than the default; at the
    default (or under a photo) the background is the robot's own white (255), the mirror's.

    Raises:
        ValueError: a colour or background that is not one (one line).
    """
    own = Appearance().background
    chosen = background != TWIN_BACKGROUND and background_kind(background) == "color"
    base = Appearance(color=parse_color(color), background=parse_color(background) if chosen else own)
    return look(
        scene,
        base,
        color=color if color != TWIN_COLOR else None,
        background=background if background != TWIN_BACKGROUND else None,
    )
