"""The robots of a Rerun log as 3-D bodies: the iCub's URDF, moved by its joints, and a blueprint.

Each robot of a run (the ``learner`` at the mirror, the ``twin`` and the
``imitator``) is the icub-models URDF logged once, statically, with its meshes
(``rerun.urdf.UrdfTree``, under ``<robot>/iCub/...`` with transform frames
prefixed ``<robot>/``), and placed in the scene (the learner beside, the
imitator and the twin facing each other as in phase 2). Every time a robot
takes a posture, each of the 10 named arm joints is logged as a transform
between its parent and child link (``<robot>/body/<joint>``); every other
joint keeps the URDF's rest. :func:`blueprint` opens the viewer on the three
bodies beside the camera images, the joint angles (degrees) and the error.

The meshes' ``package://iCub/...`` paths resolve against the ``share``
folder of icub-models (``ROS_PACKAGE_PATH``, set here for the SDK's loader).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES
from mirror_imitation.core.kinematics import urdf_path

PLACES: dict[str, tuple[tuple[float, float, float], float]] = {
    "learner": ((0.0, 1.0, 0.0), 0.0),
    "imitator": ((0.0, 0.0, 0.0), 0.0),
    "twin": ((-1.2, 0.0, 0.0), 180.0),
}
"""Where each robot stands (metres) and its turn about the vertical (degrees): the robot faces -x, so the
twin, turned, faces the imitator."""

ROOT_FRAME = "tf#/"
"""The implicit frame of the recording's root entity, which the robots' root links hang from."""


def _package_path() -> None:
    """Let the SDK's URDF loader find the meshes: their ``package://iCub`` lies in icub-models' ``share``."""
    share = str(urdf_path().parents[3])
    paths = [p for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    if share not in paths:
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join([share, *paths])


class Bodies:
    """The 3-D robots of one recording ``stream``: the URDF logged once per robot, then poses per time step."""

    def __init__(self, stream: Any, robots: tuple[str, ...]) -> None:
        import rerun as rr
        import rerun.urdf as ru

        _package_path()
        self.rr, self.stream = rr, stream
        self.joints: dict[str, dict[str, Any]] = {}
        for robot in robots:
            tree = ru.UrdfTree.from_file_path(urdf_path(), robot, frame_prefix=f"{robot}/")
            tree.log_urdf_to_recording(stream)
            (x, y, z), turn = PLACES[robot]
            place = rr.Transform3D(
                translation=[x, y, z],
                rotation=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], degrees=turn),
                parent_frame=ROOT_FRAME,
                child_frame=f"{robot}/{tree.root_link().name}",
            )
            stream.log(f"{robot}/place", place, static=True)
            found = {name: tree.get_joint_by_name(name) for name in JOINT_NAMES}
            missing = [name for name, joint in found.items() if joint is None]
            if missing:
                raise ValueError(f"the URDF {urdf_path()} has no joint(s) {missing}")
            self.joints[robot] = found

    def pose(self, robot: str, posture: np.ndarray) -> None:
        """Log ``robot``'s 10 arm joints at ``posture`` (degrees) at the stream's current time."""
        for name, angle in zip(JOINT_NAMES, np.asarray(posture, dtype=np.float64), strict=True):
            joint = self.joints[robot][name]
            self.stream.log(f"{robot}/body/{name}", joint.compute_transform(math.radians(angle), clamp=False))


def blueprint(twin: bool) -> Any:
    """The viewer's layout: the 3-D bodies, the camera images, the joint angles and the error over time."""
    import rerun.blueprint as rrb

    images = [rrb.Spatial2DView(origin="mirror/image", name="mirror (phase 1)")]
    if twin:
        images.append(rrb.Spatial2DView(origin="twin/image", name="twin (phase 2)"))
    images.append(rrb.Spatial2DView(origin="imitator/image", name="imitator (phase 2)"))
    plots = rrb.Vertical(
        rrb.TimeSeriesView(origin="learner/joints", name="learner joints (deg)"),
        rrb.TimeSeriesView(origin="imitator/joints", name="imitator joints (deg)"),
        rrb.TimeSeriesView(origin="imitation", name="NMAE (%)"),
    )
    bodies = rrb.Spatial3DView(
        origin="/", name="bodies", contents=["+ /learner/iCub/**", "+ /twin/iCub/**", "+ /imitator/iCub/**"]
    )
    return rrb.Blueprint(rrb.Horizontal(bodies, rrb.Vertical(*images), plots, column_shares=[3, 2, 2]))
