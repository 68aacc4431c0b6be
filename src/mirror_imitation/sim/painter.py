"""How a body renders a scene: the frame's randomness, its jittered view and light, and the finish of its image.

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
from typing import Any

import numpy as np

from mirror_imitation.sim.backdrop import background_image, tile_size, wall_texture
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import Scene

DEFAULT_DIFFUSE = 0.35
DEFAULT_SPECULAR = 0.05
OCCLUDER_GREY = 128
"""The occluder's grey level (0-255)."""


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
        paste = scene.background and scene.image_background and not scene.world_backdrop
        self._backdrop = background_image(scene.background, size) if paste else None
        self._occluder: tuple[int, int, int, int] | None = None
        if scene.occlusion > 0:
            side = max(1, int(round(math.sqrt(scene.occlusion) * size)))
            place = np.random.default_rng([scene.seed, 0x0CC1]).uniform(0.3, 0.7, size=2) * size
            top = int(np.clip(round(place[0] - side / 2), 0, size - side))
            left = int(np.clip(round(place[1] - side / 2), 0, size - side))
            self._occluder = (top, top + side, left, left + side)

    def wall_texture(self) -> np.ndarray | None:
        """The texture of the scene's wall in the world (see :mod:`mirror_imitation.sim.backdrop`), or ``None``."""
        if not self.scene.world_backdrop or self.scene.background is None:
            return None
        return wall_texture(background_image(self.scene.background, tile_size(self.camera)))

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
        """The final image from a raw render and its background mask: pasted backdrop, mirror, occluder, noise.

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
