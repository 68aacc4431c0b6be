"""The second body backend: the same iCub URDF in MuJoCo, rendered offscreen with OpenGL (EGL or OSMesa).

MuJoCo (the optional extra ``mujoco``) reads the icub-models URDF after two
small edits, made in memory: the ``package://`` mesh paths become absolute,
and a ``<mujoco><compiler discardvisual="false"/></mujoco>`` element keeps
the visual geoms with their URDF colours (MuJoCo's importer otherwise keeps
only the collision geoms, which carry no colour). The visual geoms are drawn
(geom group 1), the collision copies are hidden. The base is fixed (the URDF
has no floating joint), so postures are set as joint positions followed by
``mj_kinematics``: exact and instant, no physics.

The camera is MuJoCo's free camera placed like the PyBullet one (looking
from ``eye`` at ``target``, vertical field of view ``fov_deg``); the robot's
cover parts (the geoms of the URDF's red material) take
``appearance.color``, and every pixel where nothing was drawn (depth at the
far plane) is painted ``appearance.background``, as the PyBullet backend
paints the pixels its segmentation marks empty. Colour and depth come from
one render pass. Silhouettes match PyBullet's (IoU about 0.94 over random
postures); shading differs (MuJoCo's head light, no shadows). Of a
:class:`~mirror_imitation.sim.scene.Scene` it renders the background (a
photo as a textured plane behind the robot, or pasted with that mask),
noise and occlusion (post-processing with that mask); lighting and camera
jitter raise a ``ValueError``.

OpenGL: ``MUJOCO_GL`` picks the backend before MuJoCo is first imported;
this module sets it to ``egl`` (Mesa's software EGL works without a GPU or a
display) unless it is already set, e.g. to ``osmesa``. Registered in
:data:`mirror_imitation.sim.BODIES` as ``mujoco-icub``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE, as_posture
from mirror_imitation.core.kinematics import urdf_path
from mirror_imitation.sim.appearance import ICUB_RED, Appearance
from mirror_imitation.sim.backdrop import Wall, default_wall, texture_file
from mirror_imitation.sim.base import ClosesItself
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.painter import ScenePainter
from mirror_imitation.sim.scene import Scene

MUJOCO_EXTRA = 'pip install -e ".[mujoco]"'
"""How to install the optional extra this backend needs."""

_MUJOCO_ELEMENT = '<mujoco><compiler discardvisual="false"/></mujoco>'
VISUAL_GROUP = 1
"""MuJoCo's URDF importer puts visual geoms in group 1 (collision geoms in group 0)."""
WALL_GROUP = 2
"""The geom group of a scene's wall in the world."""


def import_mujoco(body: str = "mujoco-icub", extra: str = MUJOCO_EXTRA) -> Any:
    """Import MuJoCo with ``MUJOCO_GL`` defaulting to ``egl``; a one-line error naming ``body`` and its
    ``extra`` if it is missing."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as err:
        raise ModuleNotFoundError(f"the {body} body needs MuJoCo: {extra}") from err
    return mujoco


def mujoco_urdf_text() -> str:
    """The icub-models URDF as MuJoCo reads it: absolute mesh paths, visual geoms kept, collision geoms left out
    (nothing here collides, and the camera draws the visual group only: compiling their meshes was three quarters
    of a first model's compile; the images and masks are the same to the bit without them)."""
    src = urdf_path()
    text = src.read_text(encoding="utf-8").replace("package://", src.parents[3].as_posix() + "/")
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.DOTALL)
    start = text.find("<robot")
    if start < 0:
        raise RuntimeError(f"{src} is not a URDF (no <robot> element); reinstall icub-models==3.2.0")
    end = text.index(">", start) + 1
    return text[:end] + _MUJOCO_ELEMENT + text[end:]


def with_wall(mujoco: Any, spec: Any, texture: np.ndarray, wall: Wall | None = None) -> Any:
    """The model of ``spec`` compiled with the scene's ``wall`` (default: the iCub's, see
    :mod:`mirror_imitation.sim.backdrop`) behind the robot, geom group 2."""
    spec.add_texture(name="backdrop", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(texture_file(texture)))
    material = spec.add_material(name="backdrop", texrepeat=[1.0, 1.0], texuniform=False)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "backdrop"
    wall = wall or default_wall()
    half = wall.side / 2
    quat = np.zeros(4)
    # turn the plane's normal (+z) towards the camera (-x), with the texture upright
    mujoco.mju_mulQuat(quat, _axis_angle(mujoco, (0.0, 1.0, 0.0), -90.0), _axis_angle(mujoco, (0.0, 0.0, 1.0), -90.0))
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, half],  # the third size is the grid spacing MuJoCo draws a plane with: one square
        pos=list(wall.centre),
        quat=quat.tolist(),
        material="backdrop",
        group=WALL_GROUP,
        contype=0,
        conaffinity=0,
    )
    return spec.compile()


def _axis_angle(mujoco: Any, axis: tuple[float, float, float], degrees: float) -> np.ndarray:
    """The quaternion of a rotation by ``degrees`` about ``axis``."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array(axis), np.radians(degrees))
    return quat


def free_camera(mujoco: Any, camera: Camera) -> Any:
    """MuJoCo's free camera looking from ``camera.eye`` at ``camera.target`` (both shifted by the offset)."""
    eye = np.add(camera.eye, camera.offset)
    target = np.add(camera.target, camera.offset)
    forward = target - eye
    distance = float(np.linalg.norm(forward))
    forward /= distance
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = target
    cam.distance = distance
    cam.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
    cam.elevation = float(np.degrees(np.arcsin(forward[2])))
    return cam


class MujocoICub(ClosesItself):
    """One iCub in its own MuJoCo model and offscreen OpenGL context: a :class:`~mirror_imitation.sim.Body`.

    Another MuJoCo body subclasses it and replaces the model (:meth:`_load_model`,
    :meth:`_recolour`), the joints a posture sets (:meth:`_joint_addresses`,
    :meth:`_joint_values`) and the camera it renders through (:meth:`_view_camera`).

    Example::

        robot = MujocoICub(Appearance(color=parse_color("blue")), Camera(mirror=True))
        robot.set_posture([0, 90, 0, 50, 0] + [-30, 30, 0, 45, 0])
        image = robot.render()          # (224, 224, 3) uint8

    Raises:
        ModuleNotFoundError: MuJoCo is not installed (the message names the extra).
    """

    NAME = "mujoco-icub"
    """The body's name in :data:`mirror_imitation.sim.BODIES`."""
    EXTRA = MUJOCO_EXTRA
    """How to install what the body needs."""

    def __init__(
        self, appearance: Appearance = Appearance(), camera: Camera = Camera(), scene: Scene | None = None
    ) -> None:
        if scene is not None and not (scene.lit_by_default and scene.shift == scene.roll == scene.zoom == 0.0):
            raise ValueError(
                f"{self.NAME} renders a scene's background, colour, noise and occlusion only; "
                "drop light, ambient, light_az, light_el, shadow, shift, roll and zoom or use --body pybullet-icub"
            )
        mujoco = import_mujoco(self.NAME, self.EXTRA)
        self._mj = mujoco
        self.appearance = appearance
        self.camera = camera
        self.scene = scene
        view = self._view_camera(camera)
        self._painter = None if scene is None or scene.plain else ScenePainter(scene, view, appearance.background)
        texture = None if self._painter is None else self._painter.wall_texture()
        model = self._load_model(texture)
        self._wall = texture is not None
        self._recolour(model)
        model.vis.global_.fovy = view.fov_deg
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, camera.size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, camera.size)
        model.vis.quality.offsamples = 0  # no multisampling: edges do not blend with the black clear colour
        model.vis.headlight.ambient[:] = 0.35
        model.vis.headlight.diffuse[:] = 0.55
        self._model, self._data = model, mujoco.MjData(model)
        self._qpos = self._joint_addresses(model)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        self._option.geomgroup[VISUAL_GROUP] = 1
        self._option.geomgroup[WALL_GROUP] = 1
        self._cam = free_camera(mujoco, view)
        self._gl: Any = None
        self._open_gl()
        self._posture = REST_POSTURE.copy()
        self.set_posture(REST_POSTURE)

    def _view_camera(self, camera: Camera) -> Camera:
        """The camera the model is rendered through (the iCub's own: ``camera`` itself)."""
        return camera

    def _load_model(self, texture: np.ndarray | None) -> Any:
        """The compiled model, with the scene's wall textured by ``texture`` if there is one."""
        mujoco = self._mj
        try:
            if texture is None:
                return mujoco.MjModel.from_xml_string(mujoco_urdf_text())
            return with_wall(mujoco, mujoco.MjSpec.from_string(mujoco_urdf_text()), texture)
        except ValueError as err:
            raise RuntimeError(f"MuJoCo cannot load the iCub URDF ({err}); reinstall icub-models==3.2.0") from err

    def _recolour(self, model: Any) -> None:
        """Paint the cover parts (the geoms of the URDF's red material) ``appearance.color``."""
        red = np.all(np.abs(model.geom_rgba[:, :3] - np.array(ICUB_RED)) < 1e-3, axis=1)
        model.geom_rgba[red, :3] = self.appearance.color

    def _joint_addresses(self, model: Any) -> np.ndarray:
        """The ``qpos`` addresses :meth:`_joint_values` fills: the 10 paper joints."""
        missing = [n for n in JOINT_NAMES if self._mj.mj_name2id(model, self._mj.mjtObj.mjOBJ_JOINT, n) < 0]
        if missing:
            raise RuntimeError(f"the iCub URDF lacks joints {missing}; is icub-models==3.2.0 installed?")
        return np.array([model.joint(n).qposadr[0] for n in JOINT_NAMES])

    def _joint_values(self, posture: np.ndarray) -> np.ndarray:
        """The joint positions (radians) of a posture (degrees, clamped), at :meth:`_joint_addresses`."""
        return np.deg2rad(posture)

    def _open_gl(self) -> None:
        mujoco, size = self._mj, self.camera.size
        try:
            self._gl = mujoco.GLContext(size, size)
            self._gl.make_current()
        except Exception as err:
            self._gl = None
            raise RuntimeError(
                f"MuJoCo could not open an offscreen OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
                f"({err}); install Mesa (libegl1, or libosmesa6 and set MUJOCO_GL=osmesa)"
            ) from err
        self._scene = mujoco.MjvScene(self._model, maxgeom=1000)
        self._context = mujoco.MjrContext(self._model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._viewport = mujoco.MjrRect(0, 0, size, size)
        self._rgb = np.empty((size, size, 3), dtype=np.uint8)
        self._depth = np.empty((size, size), dtype=np.float32)

    @property
    def posture(self) -> np.ndarray:
        """The current posture (10 angles in degrees, paper order); a copy."""
        return self._posture.copy()

    def set_posture(self, posture: Sequence[float] | np.ndarray) -> np.ndarray:
        """Take ``posture`` at once (degrees, paper order), clamped into the paper's ranges; the posture taken."""
        p = as_posture(posture)
        self._data.qpos[self._qpos] = self._joint_values(p)
        self._mj.mj_kinematics(self._model, self._data)
        self._posture = p
        return p.copy()

    def render(self) -> np.ndarray:
        """The camera's image of the robot: (size, size, 3) uint8 RGB, mirrored if the camera is."""
        return self._render()[0]

    def render_with_mask(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render`'s image and a (size, size) bool mask, True on the robot's own pixels.

        The mask is where the render pass drew something (depth before the far
        plane), excluding the occluder, and is mirrored with the image. With a
        wall in the world, a second pass without the wall finds the robot.
        """
        image, empty = self._render()
        if self._wall:
            empty = self._robot_absent()
        if self._painter is not None:
            return image, self._painter.finish_mask(~empty)
        return image, np.ascontiguousarray(~empty[:, ::-1]) if self.camera.mirror else ~empty

    def _robot_absent(self) -> np.ndarray:
        """The raw (unmirrored) pixels where no robot geom is: another pass with the wall hidden."""
        self._option.geomgroup[WALL_GROUP] = 0
        try:
            self._draw()
        finally:
            self._option.geomgroup[WALL_GROUP] = 1
        return np.flipud(self._depth) >= 1.0

    def _render(self) -> tuple[np.ndarray, np.ndarray]:
        """The final image and the raw (unmirrored) mask of the pixels where nothing was drawn."""
        self._draw()
        image = np.flipud(self._rgb).copy()
        empty = np.flipud(self._depth) >= 1.0
        if self._painter is not None:
            return self._painter.finish(image, empty, self._painter.frame_rng(self._posture)), empty
        image[empty] = np.round(np.array(self.appearance.background) * 255).astype(np.uint8)
        if self.camera.mirror:
            image = np.ascontiguousarray(image[:, ::-1])
        return image, empty

    def _draw(self) -> None:
        """One render pass into the colour and depth buffers."""
        if self._gl is None:
            raise RuntimeError("this MuJoCo body is closed")
        mujoco = self._mj
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self._model, self._data, self._option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._viewport, self._context)

    def close(self) -> None:
        """Free the OpenGL context (idempotent)."""
        if self._gl is not None:
            self._context.free()
            self._gl.free()
        self._gl = None
