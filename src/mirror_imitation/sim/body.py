"""The body protocol, its registry of backends and its conformance check.

A body is something that takes a posture and shows what a camera sees of
it. A body follows the :class:`Body` protocol (``posture``, ``set_posture``,
``render``, ``render_with_mask``, ``close``) and is built by name from :data:`BODIES` with
:func:`make_body`; ``pybullet-icub`` (the iCub in headless PyBullet) is the
first backend, ``mujoco-icub`` (the same URDF in MuJoCo; optional extra
``mujoco``) the second, ``mujoco-humanoid`` (a body of another shape, dm-control's
CMU humanoid posed from the iCub's angles; optional extra ``humanoid``) the third. :func:`check_body` checks a backend against the contract, as
Gymnasium's ``check_env`` does for environments. Smooth movement lives in
:mod:`mirror_imitation.sim.motion`, not in the backends.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from mirror_imitation.core.joints import N_DOF, PAPER_RANGES_DEG, REST_POSTURE
from mirror_imitation.registry import Accepts, Registry
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene

DEFAULT_BODY = "pybullet-icub"


@runtime_checkable
class Body(Protocol):
    """A robot body posed kinematically and seen through its camera."""

    appearance: Appearance
    camera: Camera

    @property
    def posture(self) -> np.ndarray:
        """The current posture: 10 angles in degrees, paper order (a copy)."""
        ...

    def set_posture(self, posture: object) -> np.ndarray:
        """Take ``posture`` at once (clamped into the paper's ranges); return the posture taken."""
        ...

    def render(self) -> np.ndarray:
        """The camera's image: (size, size, 3) uint8 RGB, flipped left-right if the camera mirrors."""
        ...

    def render_with_mask(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render`'s image (bit for bit) and a (size, size) bool mask, True on the robot's own pixels.

        The mask excludes the background, a backdrop and an occluder, and is
        flipped left-right with the image when the camera mirrors.
        """
        ...

    def close(self) -> None:
        """Release the backend's resources (idempotent)."""
        ...


BodyFactory = Callable[..., Body]
"""``factory(appearance, camera) -> Body``; a backend that renders scenes also takes ``scene=``."""

BODIES: Registry[BodyFactory] = Registry("body backend", "mirror_imitation.bodies")
"""Body backends by name."""
BODIES.register("pybullet-icub", "mirror_imitation.sim.pybullet_icub:PyBulletICub", doc="the iCub in headless PyBullet")
BODIES.register(
    "mujoco-icub",
    "mirror_imitation.sim.mujoco_icub:MujocoICub",
    accepts=Accepts(extra="mujoco"),
    doc="the iCub in MuJoCo, rendered offscreen (optional extra: pip install -e '.[mujoco]')",
)
BODIES.register(
    "mujoco-humanoid",
    "mirror_imitation.sim.mujoco_humanoid:MujocoHumanoid",
    accepts=Accepts(extra="humanoid"),
    doc="a human-shaped twin: dm-control's CMU humanoid in MuJoCo, its arms fitted to the iCub's "
    "(optional extra: pip install -e '.[humanoid]')",
)


def make_body(
    name: str = DEFAULT_BODY,
    appearance: Appearance = Appearance(),
    camera: Camera = Camera(),
    scene: Scene | None = None,
) -> Body:
    """Build the body backend ``name`` with this appearance, camera and scene.

    A scene the appearance alone shows (:attr:`Scene.plain`: a colour
    background, no lighting, noise, jitter or occlusion) is not passed on,
    so such bodies are built exactly as before scenes existed.

    Raises:
        ValueError: the scene needs a backend that renders scenes and ``name`` does not.
    """
    factory = BODIES.load(name)
    if scene is None or scene.plain:
        return factory(appearance, camera)
    try:
        takes_scene = "scene" in inspect.signature(factory).parameters
    except (TypeError, ValueError):
        takes_scene = False
    if not takes_scene:
        raise ValueError(
            f"body backend {name!r} does not render scenes (photo backgrounds, lighting, noise, jitter, occlusion); "
            "use --body pybullet-icub or the clean scene"
        )
    return factory(appearance, camera, scene=scene)


def background_fraction(image: np.ndarray, appearance: Appearance) -> float:
    """The fraction of an image's pixels that are exactly the background colour."""
    colour = np.round(np.array(appearance.background) * 255).astype(np.uint8)
    return float(np.all(image == colour, axis=-1).mean())


def check_body(body: object) -> None:
    """Check that ``body`` follows the :class:`Body` contract; the error says what to fix.

    It starts at the rest pose, takes a posture and reports it back, clamps
    out-of-range angles, renders (size, size, 3) uint8 images in which the
    robot is visible, renders the same posture to the same pixels, gives
    with :meth:`Body.render_with_mask` the same image and a robot mask that
    covers part of the image and follows the posture, and closes twice
    without error.
    """
    for name in ("posture", "set_posture", "render", "render_with_mask", "close", "camera", "appearance"):
        if not hasattr(body, name):
            raise TypeError(
                f"a body needs a {name!r} attribute (see mirror_imitation.sim.Body); {type(body).__name__} has none"
            )
    if not isinstance(body, Body):
        raise TypeError(f"{type(body).__name__} does not follow mirror_imitation.sim.Body; add the missing members")
    if not np.array_equal(body.posture, REST_POSTURE):
        raise ValueError(f"a new body must start at the rest pose {REST_POSTURE.tolist()}, got {body.posture.tolist()}")
    pose = np.array([-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0])
    taken = np.asarray(body.set_posture(pose))
    if taken.shape != (N_DOF,) or not np.array_equal(taken, pose) or not np.array_equal(body.posture, pose):
        raise ValueError("set_posture(p) must take p and return it; posture must then report p")
    clamped = body.set_posture(pose + np.where(np.arange(N_DOF) == 0, -500.0, 0.0))
    if clamped[0] != PAPER_RANGES_DEG[0, 0]:
        raise ValueError(
            f"set_posture must clamp angles into the paper's ranges; r_shoulder_pitch -560 gave {clamped[0]}"
        )
    body.set_posture(pose)
    image = body.render()
    size = body.camera.size
    if not isinstance(image, np.ndarray) or image.shape != (size, size, 3) or image.dtype != np.uint8:
        got = getattr(image, "shape", None), getattr(image, "dtype", None)
        raise ValueError(f"render() must give a ({size}, {size}, 3) uint8 image, got {got}")
    if background_fraction(image, body.appearance) > 0.995:
        raise ValueError("render() shows no robot with the default camera; check the camera and the backend's scene")
    if not np.array_equal(body.render(), image):
        raise ValueError("render() must be deterministic: the same posture must give the same pixels")
    mask = _check_mask(body, image, size)
    body.set_posture(REST_POSTURE)
    if np.array_equal(body.render(), image):
        raise ValueError("render() must show the posture: two postures gave the same image")
    if np.array_equal(body.render_with_mask()[1], mask):
        raise ValueError("render_with_mask() must follow the posture: two postures gave the same robot mask")
    body.close()
    body.close()


def _check_mask(body: Body, image: np.ndarray, size: int) -> np.ndarray:
    """Check ``body.render_with_mask()`` at the current posture against ``render()``'s ``image``; its mask."""
    pair = body.render_with_mask()
    if not isinstance(pair, tuple) or len(pair) != 2:
        raise ValueError(f"render_with_mask() must give a tuple (image, mask), got {type(pair).__name__}")
    again, mask = pair
    if not isinstance(again, np.ndarray) or not np.array_equal(again, image) or again.dtype != image.dtype:
        raise ValueError("render_with_mask() must give render()'s image bit for bit (the same frame draw)")
    if not isinstance(mask, np.ndarray) or mask.shape != (size, size) or mask.dtype != np.bool_:
        got = getattr(mask, "shape", None), getattr(mask, "dtype", None)
        raise ValueError(f"render_with_mask() must give a ({size}, {size}) bool mask, got {got}")
    share = float(mask.mean())
    if not 0.005 < share < 0.995:
        raise ValueError(
            f"render_with_mask()'s mask must be True on the robot's pixels only; it covers {share:.1%} of the image"
        )
    return mask
