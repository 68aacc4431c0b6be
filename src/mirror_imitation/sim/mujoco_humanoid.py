"""A body of another shape: the CMU humanoid of dm-control in MuJoCo, posed from the iCub's 10 angles.

The model is ``dm_control/locomotion/walkers/assets/humanoid_CMU_V2020.xml``,
read from the ``dm-control`` wheel (the optional extra ``humanoid``) by
:mod:`importlib.metadata`, without importing dm-control. MuJoCo compiles it
with three changes made in memory: the body is turned into the iCub's root
frame (it faces -x, its left arm on -y, z up), its lights are dropped (the
head light shines as on the MuJoCo iCub) and its geoms are drawn in the
visual group.

A posture's arms are set by :mod:`mirror_imitation.sim.humanoid_fit`: per
arm, humerus rz/ry/rx and radius rx point the upper arm and forearm where
the iCub's point; the rest of the body keeps its zero posture (a T-pose with
the legs apart), the hands included (wrist_prosup is not shown). The
mirror convention holds: the humanoid's right arm takes the iCub's ``r_``
angles. :attr:`MujocoHumanoid.fit_error` states each posture's fit error in
degrees; a fit worse than :data:`~mirror_imitation.sim.humanoid_fit.FIT_BOUND_DEG`
logs a warning and is counted (:attr:`MujocoHumanoid.over_bound`).

The camera frames it as the iCub's frames the iCub: the same camera moved
from the iCub's shoulder midpoint to the humanoid's and scaled by the ratio
of their arm lengths (about 1.5); a scene's wall is moved the same way. Its
one material takes ``appearance.color``; the robot's own colour (red, the
default) shows the humanoid's own skin tone (``skin`` of
:data:`~mirror_imitation.sim.appearance.COLORS`). Registered in
:data:`mirror_imitation.sim.BODIES` as ``mujoco-humanoid``.
"""

from __future__ import annotations

import importlib.metadata
import logging
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.sim.appearance import COLORS, ICUB_RED, Appearance
from mirror_imitation.sim.backdrop import Wall, default_wall
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.humanoid_fit import FIT_BOUND_DEG, ArmGeometry, fit_postures, icub_arms
from mirror_imitation.sim.mujoco_icub import VISUAL_GROUP, MujocoICub, import_mujoco, with_wall
from mirror_imitation.sim.scene import Scene

log = logging.getLogger(__name__)

HUMANOID_EXTRA = 'pip install -e ".[humanoid]"'
"""How to install the optional extra this backend needs."""
MODEL_FILE = "dm_control/locomotion/walkers/assets/humanoid_CMU_V2020.xml"
"""The model's path inside the dm-control wheel."""
SKIN = COLORS["skin"]
"""The humanoid's own colour (shown when the appearance asks for the robot's own red)."""
TO_ROOT_FRAME = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""The model's frame (x left, y up, z forward) turned into the iCub's root frame (-y left, z up, -x forward)."""
MATERIAL = "self"
"""The model's one material, of every part of the body."""
ARM_JOINTS = ("humerusrz", "humerusry", "humerusrx", "radiusrx")
"""The joints of one arm the fit sets, after the side's letter (``r``, ``l``)."""


def model_file() -> Path:
    """The humanoid's model file in the installed dm-control wheel (found without importing dm-control).

    Raises:
        ModuleNotFoundError: dm-control is not installed, or its wheel lacks the file (one line naming the extra).
    """
    try:
        dist = importlib.metadata.distribution("dm-control")
    except importlib.metadata.PackageNotFoundError:
        raise ModuleNotFoundError(f"the mujoco-humanoid body needs dm-control: {HUMANOID_EXTRA}") from None
    path = Path(str(dist.locate_file(MODEL_FILE)))
    if not path.is_file():
        raise ModuleNotFoundError(
            f"dm-control {dist.version} has no {MODEL_FILE}; the mujoco-humanoid body needs dm-control==1.0.50: "
            f"{HUMANOID_EXTRA}"
        )
    return path


def _spec(mujoco: Any) -> Any:
    """The humanoid's model spec turned into the iCub's frame, its lights dropped, every geom visual."""
    spec = mujoco.MjSpec.from_file(str(model_file()))
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, TO_ROOT_FRAME.flatten())
    spec.body("root").quat = quat
    for light in list(spec.lights):
        spec.delete(light)
    for geom in spec.geoms:
        geom.group = VISUAL_GROUP
    return spec


@dataclass(frozen=True)
class Frame:
    """Where the humanoid stands against the iCub: both shoulder midpoints (metres) and the arm-length ratio."""

    icub_shoulders: np.ndarray
    shoulders: np.ndarray
    scale: float

    def place(self, point: tuple[float, float, float] | np.ndarray) -> tuple[float, float, float]:
        """A point of the iCub's world at the same place relative to the humanoid."""
        out = self.shoulders + self.scale * (np.asarray(point, float) - self.icub_shoulders)
        return (float(out[0]), float(out[1]), float(out[2]))

    def camera(self, camera: Camera) -> Camera:
        """``camera`` (of the iCub's world) moved and scaled onto the humanoid; its offset is scaled too."""
        offset = tuple(float(v) * self.scale for v in camera.offset)
        return replace(camera, eye=self.place(camera.eye), target=self.place(camera.target), offset=offset)

    def wall(self, wall: Wall) -> Wall:
        """A scene's wall moved and scaled as the camera is."""
        return Wall(centre=self.place(wall.centre), side=wall.side * self.scale)


@cache
def geometry() -> tuple[tuple[ArmGeometry, ArmGeometry], Frame]:
    """The humanoid's arms (right, left) and its :class:`Frame` against the iCub, read from the model once."""
    mujoco = import_mujoco("mujoco-humanoid", HUMANOID_EXTRA)
    model = _spec(mujoco).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    arms = []
    for side in "rl":
        joints = [model.joint(side + name) for name in ARM_JOINTS]
        base = data.body(side + "humerus").xmat.reshape(3, 3).copy()
        ranges = np.array([model.jnt_range[j.id] for j in joints])
        axes = np.array([model.jnt_axis[j.id] for j in joints])
        arms.append(ArmGeometry(base, axes, ranges[:, 0].copy(), ranges[:, 1].copy()))
    points = {n: data.body(n).xpos.copy() for side in "rl" for n in (side + "humerus", side + "radius", side + "wrist")}
    length = np.mean(
        [
            np.linalg.norm(points[s + "radius"] - points[s + "humerus"])
            + np.linalg.norm(points[s + "wrist"] - points[s + "radius"])
            for s in "rl"
        ]
    )
    shoulders = (points["rhumerus"] + points["lhumerus"]) / 2
    icub_shoulders, icub_length = icub_frame()
    return (arms[0], arms[1]), Frame(icub_shoulders, shoulders, float(length / icub_length))


def icub_frame() -> tuple[np.ndarray, float]:
    """The iCub's shoulder midpoint (the shoulder-pitch origins' mean) and its arm length (upper arm plus
    forearm, at the rest posture), in metres."""
    shoulders, lengths = [], []
    for i, kin in enumerate(icub_arms()):
        elbow, wrist, _, _ = kin.segments(REST_POSTURE[5 * i : 5 * i + 5])
        shoulders.append(kin.shoulder)
        lengths.append(np.linalg.norm(elbow[0] - kin.shoulder) + np.linalg.norm(wrist[0] - elbow[0]))
    return np.mean(shoulders, axis=0), float(np.mean(lengths))


def fit_errors(postures: object) -> np.ndarray:
    """Each posture's fit error (N,) in degrees on the humanoid (see :mod:`~mirror_imitation.sim.humanoid_fit`)."""
    return fit_postures(geometry()[0], postures)[1]


class MujocoHumanoid(MujocoICub):
    """The CMU humanoid in its own MuJoCo model and offscreen OpenGL context: a :class:`~mirror_imitation.sim.Body`.

    Example::

        twin = MujocoHumanoid(Appearance(), Camera())
        twin.set_posture([0, 90, 0, 50, 0] + [-30, 30, 0, 45, 0])
        twin.fit_error                  # degrees: how far its arms point from the iCub's
        image = twin.render()           # (224, 224, 3) uint8

    Raises:
        ModuleNotFoundError: MuJoCo or dm-control is not installed (the message names the extra).
    """

    NAME = "mujoco-humanoid"
    EXTRA = HUMANOID_EXTRA
    fit_bound_deg: float = FIT_BOUND_DEG
    """A fit worse than this (degrees) warns and is counted."""
    shoulder_limits: bool = False
    """Keep the shoulders inside the model's joint ranges (the model's ``humerusrz`` range is the same
    on both arms, not mirrored, so about a quarter of the iCub's arm postures then fit worse than the
    bound); without them each shoulder is a ball joint and every fit is exact."""

    def __init__(
        self, appearance: Appearance = Appearance(), camera: Camera = Camera(), scene: Scene | None = None
    ) -> None:
        model_file()  # a missing extra is named before anything else is built
        self._arms, self._frame = geometry()
        self.fit_error = 0.0
        """The fit error (degrees) of the current posture: the worst angle between a humanoid and an iCub arm segment."""
        self.over_bound = 0
        """How many postures taken so far fitted worse than :attr:`fit_bound_deg`."""
        super().__init__(appearance, camera, scene)

    @staticmethod
    def fit_errors(postures: object) -> np.ndarray:
        """Each posture's fit error (N,) in degrees, without rendering (see :func:`fit_errors`)."""
        return fit_errors(postures)

    def arm_directions(self) -> np.ndarray:
        """The directions (2, 2, 3) of the (right, left) arm's (upper arm, forearm) as MuJoCo posed them."""
        xpos = {n: self._data.body(n).xpos for s in "rl" for n in (s + "humerus", s + "radius", s + "wrist")}
        out = np.array(
            [[xpos[s + "radius"] - xpos[s + "humerus"], xpos[s + "wrist"] - xpos[s + "radius"]] for s in "rl"]
        )
        return out / np.linalg.norm(out, axis=2, keepdims=True)

    def _view_camera(self, camera: Camera) -> Camera:
        return self._frame.camera(camera)

    def _load_model(self, texture: np.ndarray | None) -> Any:
        spec = _spec(self._mj)
        if texture is None:
            return spec.compile()
        return with_wall(self._mj, spec, texture, self._frame.wall(default_wall()))

    def _recolour(self, model: Any) -> None:
        colour = SKIN if np.allclose(self.appearance.color, ICUB_RED) else self.appearance.color
        model.mat_rgba[model.material(MATERIAL).id, :3] = colour

    def _joint_addresses(self, model: Any) -> np.ndarray:
        return np.array([model.joint(side + name).qposadr[0] for side in "rl" for name in ARM_JOINTS])

    def _joint_values(self, posture: np.ndarray) -> np.ndarray:
        angles, error = fit_postures(self._arms, posture, self.shoulder_limits)
        self.fit_error = float(error[0])
        if self.fit_error > self.fit_bound_deg:
            self.over_bound += 1
            log.warning(
                "the humanoid cannot take posture %s: its arms point up to %.1f degrees off the iCub's (bound %.1f)",
                np.round(posture, 2).tolist(),
                self.fit_error,
                self.fit_bound_deg,
            )
        return angles[0].reshape(-1)
