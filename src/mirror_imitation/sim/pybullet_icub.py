"""The first body backend: the iCub in a headless PyBullet simulator, posed kinematically.

Each :class:`PyBulletICub` owns one PyBullet DIRECT client (no display, no
physics steps) holding one iCub loaded from the icub-models URDF with its
base fixed. Postures are set with ``resetJointState``: exact and instant.
Only the paper's 10 arm joints move; every other joint stays at 0. Its
:class:`~mirror_imitation.sim.camera.Camera` renders RGB uint8 images with
PyBullet's software renderer, deterministically (the same posture gives the
same pixels); ``mirror=True`` flips the image left-right, which is what a
real mirror shows. A :class:`~mirror_imitation.sim.scene.Scene` adds a
photo background (a textured wall behind the robot, or composited off the
robot with PyBullet's segmentation mask), lighting, camera jitter,
occlusion and sensor noise. Registered in :data:`mirror_imitation.sim.BODIES` as
``pybullet-icub``.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE, as_posture
from mirror_imitation.core.kinematics import urdf_path
from mirror_imitation.sim.appearance import ICUB_RED, Appearance
from mirror_imitation.sim.backdrop import default_wall, texture_file
from mirror_imitation.sim.base import ClosesItself
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.painter import ScenePainter
from mirror_imitation.sim.scene import Scene

log = logging.getLogger(__name__)

_RED_RGBA_TEXT = 'rgba="0.635 0.137 0.114 1"'


@contextmanager
def _quiet_fds() -> Iterator[None]:
    """Silence C-level stdout/stderr (the URDF loader prints thousands of warnings)."""
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def _colored_urdf(color: tuple[float, float, float]) -> Path:
    """The iCub URDF with its red cover material recoloured, cached by colour.

    The cached file is compared with what it must hold, byte for byte, before
    PyBullet reads it: one damaged anywhere (a crash, a full disk, an edit) is
    written again first.
    """
    src = urdf_path()
    if np.allclose(color, ICUB_RED, atol=1e-4):
        return src
    rgba = 'rgba="{:.4f} {:.4f} {:.4f} 1"'.format(*color)
    tag = hashlib.sha256(f"{src}|{rgba}".encode()).hexdigest()[:10]
    dest = fileio.cache_dir() / "urdf" / f"icub-{tag}.urdf"
    text = src.read_text(encoding="utf-8")
    if _RED_RGBA_TEXT not in text:
        raise RuntimeError(f"{src} has no red cover material to recolour; is icub-models==3.2.0 installed?")
    # PyBullet resolves package:// only next to the URDF, so point the meshes at their absolute path.
    data = text.replace(_RED_RGBA_TEXT, rgba).replace("package://", src.parents[3].as_posix() + "/").encode("utf-8")
    if _holds(dest, data):
        return dest
    fileio.check_cache_file(dest, "the recoloured iCub URDF")
    if dest.exists():
        log.warning("the cached recoloured URDF %s is damaged; writing it again", dest)
    fileio.write_bytes(dest, data)
    return dest


def _holds(path: Path, data: bytes) -> bool:
    """Whether file ``path`` holds exactly ``data``."""
    try:
        return path.is_file() and path.stat().st_size == len(data) and path.read_bytes() == data
    except OSError:
        return False


def centred(projection: Sequence[float], size: int) -> list[float]:
    """``projection`` (OpenGL, column-major) moved half a pixel left, onto TinyRenderer's pixel centres.

    TinyRenderer samples a pixel at its corner, not its centre, so its picture of a body on the
    optical axis sits half a pixel right of the image's middle, and a left-right flip (a mirror)
    moves it a whole pixel: the twin's image of a posture stood 1 px right of the mirror's image
    of the same posture (mask IoU 0.90). Shifting clip-space x by half a pixel (``-1/size`` in NDC,
    times w = -z) puts the optical axis on the middle, as MuJoCo has it, so flipped and unflipped
    views agree (IoU 0.99).
    """
    out = list(projection)
    out[8] += 1.0 / size
    return out


class PyBulletICub(ClosesItself):
    """One iCub in its own headless PyBullet client: a :class:`~mirror_imitation.sim.Body`.

    Example::

        robot = PyBulletICub(Appearance(color=parse_color("blue")), Camera(mirror=True))
        robot.set_posture([0, 90, 0, 50, 0] + [-30, 30, 0, 45, 0])
        image = robot.render()          # (224, 224, 3) uint8
        robot.named_posture()["r_shoulder_roll"]   # 90.0
    """

    def __init__(
        self, appearance: Appearance = Appearance(), camera: Camera = Camera(), scene: Scene | None = None
    ) -> None:
        import pybullet as pb

        self._pb = pb
        self.appearance = appearance
        self.camera = camera
        self.scene = scene
        self._painter = None if scene is None or scene.plain else ScenePainter(scene, camera, appearance.background)
        self._client: int | None = pb.connect(pb.DIRECT)
        original = urdf_path()
        pb.setAdditionalSearchPath(str(original.parents[3]), physicsClientId=self._client)
        self._body = self._load(pb, _colored_urdf(appearance.color))
        info = (
            pb.getJointInfo(self._body, j, physicsClientId=self._client)
            for j in range(pb.getNumJoints(self._body, physicsClientId=self._client))
        )
        index = {i[1].decode(): i[0] for i in info}
        missing = [n for n in JOINT_NAMES if n not in index]
        if missing:
            raise RuntimeError(f"the iCub URDF lacks joints {missing}; is icub-models==3.2.0 installed?")
        self._joints = [index[n] for n in JOINT_NAMES]
        self._posture = REST_POSTURE.copy()
        self._view, self._projection = self._matrices(camera)
        texture = None if self._painter is None else self._painter.wall_texture()
        if texture is not None:
            self._add_wall(texture)
        self.set_posture(REST_POSTURE)

    def _add_wall(self, texture: np.ndarray) -> None:
        """Put the scene's photo on a wall behind the robot (see :mod:`mirror_imitation.sim.backdrop`)."""
        pb, cid = self._pb, self._client
        corners = default_wall().corners.tolist()
        shape = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=corners,
            indices=[0, 2, 1, 0, 3, 2],  # wound so that the side facing the camera is drawn
            uvs=[[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],  # PyBullet's v runs up the image
            normals=[[-1.0, 0.0, 0.0]] * 4,
            physicsClientId=cid,
        )
        wall = pb.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, physicsClientId=cid)
        image = pb.loadTexture(str(texture_file(texture)), physicsClientId=cid)
        pb.changeVisualShape(wall, -1, textureUniqueId=image, rgbaColor=[1, 1, 1, 1], physicsClientId=cid)

    def _load(self, pb: object, path: Path) -> int:
        """Load the URDF (a recoloured one was checked whole by :func:`_colored_urdf`).

        Without its collision shapes: nothing here collides or simulates dynamics (a posture is set, not reached),
        the renderer draws the visual shapes only, and reading the 41 collision meshes was three quarters of a
        body's start (the images, masks and link positions are the same to the bit without them).
        """
        flags = self._pb.URDF_MERGE_FIXED_LINKS | self._pb.URDF_IGNORE_COLLISION_SHAPES
        try:
            with _quiet_fds():
                return int(self._pb.loadURDF(str(path), useFixedBase=True, flags=flags, physicsClientId=self._client))
        except self._pb.error as err:
            raise RuntimeError(
                f"PyBullet cannot load the iCub URDF {path} ({err}); reinstall icub-models==3.2.0"
            ) from err

    def _matrices(self, cam: Camera) -> tuple[list[float], list[float]]:
        eye = np.add(cam.eye, cam.offset).tolist()
        target = np.add(cam.target, cam.offset).tolist()
        view = self._pb.computeViewMatrix(eye, target, [0.0, 0.0, 1.0], physicsClientId=self._client)
        proj = self._pb.computeProjectionMatrixFOV(cam.fov_deg, 1.0, 0.05, 10.0, physicsClientId=self._client)
        return view, centred(proj, cam.size)

    @property
    def posture(self) -> np.ndarray:
        """The current posture (10 angles in degrees, paper order); a copy."""
        return self._posture.copy()

    def named_posture(self) -> dict[str, float]:
        """The current angle of each joint, by name: ``{'r_shoulder_pitch': ..., ...}``."""
        return dict(zip(JOINT_NAMES, self._posture.tolist(), strict=True))

    def link_position(self, joint: str) -> np.ndarray:
        """World position (metres) of the frame of the link that joint ``joint`` moves, as PyBullet computes it.

        Raises:
            ValueError: the URDF has no joint of that name.
        """
        pb, cid = self._pb, self._client
        names = [
            pb.getJointInfo(self._body, j, physicsClientId=cid)[1].decode()
            for j in range(pb.getNumJoints(self._body, physicsClientId=cid))
        ]
        if joint not in names:
            raise ValueError(f"the iCub URDF has no joint {joint!r}")
        state = pb.getLinkState(self._body, names.index(joint), computeForwardKinematics=True, physicsClientId=cid)
        return np.array(state[4], dtype=np.float64)

    def set_posture(self, posture: Sequence[float] | np.ndarray) -> np.ndarray:
        """Take ``posture`` at once (degrees, paper order), clamped into the paper's ranges.

        Returns:
            The posture actually taken (after clamping).

        Raises:
            ValueError: not 10 finite angles.
        """
        p = as_posture(posture)
        for joint, angle in zip(self._joints, np.deg2rad(p), strict=True):
            self._pb.resetJointState(self._body, joint, float(angle), physicsClientId=self._client)
        self._posture = p
        return p.copy()

    def render(self) -> np.ndarray:
        """The camera's image of the robot: (size, size, 3) uint8 RGB, mirrored if the camera is."""
        if self._painter is not None:
            return self._render_scene(self._painter)[0]
        return self._render_plain()[0]

    def render_with_mask(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render`'s image and a (size, size) bool mask, True on the robot's own pixels.

        The mask comes from the same ``getCameraImage`` call's segmentation buffer
        (so the image is bit for bit :meth:`render`'s), excludes the background,
        backdrop and occluder, and is mirrored with the image.
        """
        if self._painter is not None:
            image, seg = self._render_scene(self._painter)
            return image, self._painter.finish_mask(seg == self._body)
        image, seg = self._render_plain()
        mask = seg == self._body
        return image, np.ascontiguousarray(mask[:, ::-1]) if self.camera.mirror else mask

    def _render_plain(self) -> tuple[np.ndarray, np.ndarray]:
        """The image without a scene and the raw (unmirrored) segmentation buffer."""
        pb, size = self._pb, self.camera.size
        _, _, rgba, _, seg = pb.getCameraImage(
            size, size, self._view, self._projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=self._client
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()
        segmentation = np.asarray(seg).reshape(size, size)
        image[segmentation < 0] = np.round(np.array(self.appearance.background) * 255).astype(np.uint8)
        if self.camera.mirror:
            image = np.ascontiguousarray(image[:, ::-1])
        return image, segmentation

    def _render_scene(self, painter: ScenePainter) -> tuple[np.ndarray, np.ndarray]:
        """The image in the body's scene (this frame's jittered view and light, then the painter's finish) and the
        raw (unmirrored) segmentation buffer."""
        pb, size, cid = self._pb, self.camera.size, self._client
        rng = painter.frame_rng(self._posture)
        view, projection = self._view, self._projection
        if painter.jitters:
            eye, target, up, fov = painter.view(rng)
            view = pb.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist(), physicsClientId=cid)
            projection = centred(pb.computeProjectionMatrixFOV(fov, 1.0, 0.05, 10.0, physicsClientId=cid), size)
        _, _, rgba, _, seg = pb.getCameraImage(
            size,
            size,
            view,
            projection,
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=cid,
            **painter.light_arguments(),
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]
        segmentation = np.asarray(seg).reshape(size, size)
        return painter.finish(image, segmentation < 0, rng), segmentation

    def close(self) -> None:
        """Disconnect the simulator client (idempotent)."""
        if self._client is not None and self._pb.isConnected(self._client):
            self._pb.disconnect(self._client)
        self._client = None
