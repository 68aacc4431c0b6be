"""The iCub body in a headless PyBullet simulator, posed kinematically, seen by a camera.

Each :class:`Robot` owns one PyBullet DIRECT client (no display, no physics
steps) holding one iCub loaded from the icub-models URDF with its base fixed.
Postures are set with ``resetJointState``: exact and instant. Only the
paper's 10 arm joints move; every other joint stays at 0. A :class:`Camera`
in front of the robot renders 224x224 RGB uint8 images with PyBullet's
software renderer, deterministically (the same posture gives the same
pixels); ``mirror=True`` flips the image left-right, which is what a real
mirror shows.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import fileio
from .body import JOINT_NAMES, REST_POSTURE, as_posture
from .kinematics import urdf_path

ICUB_RED: tuple[float, float, float] = (0.635, 0.137, 0.114)
"""The colour of the iCub's cover parts in icub-models."""

COLORS: dict[str, tuple[float, float, float]] = {
    "red": ICUB_RED,
    "blue": (0.114, 0.224, 0.735),
    "green": (0.137, 0.55, 0.18),
    "yellow": (0.9, 0.78, 0.1),
    "black": (0.08, 0.08, 0.08),
    "white": (0.9, 0.9, 0.9),
}
"""Named cover colours (RGB in [0, 1]) accepted by :func:`parse_color`."""

_RED_RGBA_TEXT = 'rgba="0.635 0.137 0.114 1"'


def parse_color(value: str | Sequence[float]) -> tuple[float, float, float]:
    """A colour from a name in :data:`COLORS`, ``"#rrggbb"``, ``"r,g,b"`` or an RGB sequence.

    Components given as numbers may be in [0, 1] or, if any exceeds 1, in [0, 255].
    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text in COLORS:
            return COLORS[text]
        if text.startswith("#") and len(text) == 7:
            try:
                return tuple(int(text[i : i + 2], 16) / 255.0 for i in (1, 3, 5))  # type: ignore[return-value]
            except ValueError:
                pass
        elif "," in text:
            try:
                return parse_color([float(p) for p in text.split(",")])
            except ValueError:
                pass
        raise ValueError(f"unknown colour {value!r}: use one of {', '.join(COLORS)}, '#rrggbb' or 'r,g,b'")
    rgb = [float(v) for v in value]
    if len(rgb) != 3 or not all(np.isfinite(rgb)) or min(rgb) < 0:
        raise ValueError(f"a colour has 3 non-negative components, got {value!r}")
    scale = 255.0 if max(rgb) > 1.0 else 1.0
    if max(rgb) > 255.0:
        raise ValueError(f"colour components must be in [0, 1] or [0, 255], got {value!r}")
    return tuple(c / scale for c in rgb)  # type: ignore[return-value]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in front of the robot (world frame = robot root frame, metres).

    The default keeps both arms in the frame for any in-range posture.
    ``offset`` shifts eye and target together (a changed viewpoint);
    ``mirror`` flips the image left-right, as a mirror would.
    """

    eye: tuple[float, float, float] = (-1.2, 0.0, 0.25)
    target: tuple[float, float, float] = (0.0, 0.0, 0.12)
    fov_deg: float = 60.0
    size: int = 224
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mirror: bool = False

    def __post_init__(self) -> None:
        for name in ("eye", "target", "offset"):
            v = getattr(self, name)
            if len(v) != 3 or not np.isfinite(v).all():
                raise ValueError(f"camera {name} must be 3 finite numbers (metres), got {v!r}")
        if not 1.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"camera fov_deg must be in [1, 170], got {self.fov_deg}")
        if not 16 <= self.size <= 2048:
            raise ValueError(f"camera size must be in [16, 2048] pixels, got {self.size}")
        if np.allclose(self.eye, self.target):
            raise ValueError("camera eye and target must differ")


@dataclass(frozen=True)
class Appearance:
    """How the robot looks: the colour of its cover parts and the background (RGB in [0, 1])."""

    color: tuple[float, float, float] = ICUB_RED
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "color", parse_color(self.color))
        object.__setattr__(self, "background", parse_color(self.background))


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
    """The iCub URDF with its red cover material recoloured, cached by colour."""
    src = urdf_path()
    if np.allclose(color, ICUB_RED, atol=1e-4):
        return src
    rgba = 'rgba="{:.4f} {:.4f} {:.4f} 1"'.format(*color)
    tag = hashlib.sha256(f"{src}|{rgba}".encode()).hexdigest()[:10]
    dest = fileio.cache_dir() / "urdf" / f"icub-{tag}.urdf"
    if not dest.is_file():
        text = src.read_text(encoding="utf-8")
        if _RED_RGBA_TEXT not in text:
            raise RuntimeError(f"{src} has no red cover material to recolour; is icub-models==3.2.0 installed?")
        # PyBullet resolves package:// only next to the URDF, so point the meshes at their absolute path.
        text = text.replace(_RED_RGBA_TEXT, rgba).replace("package://", src.parents[3].as_posix() + "/")
        fileio.write_bytes(dest, text.encode("utf-8"))
    return dest


class Robot:
    """One iCub in its own headless PyBullet client.

    Example::

        robot = Robot(Appearance(color=parse_color("blue")), Camera(mirror=True))
        robot.set_posture([0, 90, 0, 50, 0] + [-30, 30, 0, 45, 0])
        image = robot.render()          # (224, 224, 3) uint8
        robot.named_posture()["r_shoulder_roll"]   # 90.0
    """

    def __init__(self, appearance: Appearance = Appearance(), camera: Camera = Camera()) -> None:
        import pybullet as pb

        self._pb = pb
        self.appearance = appearance
        self.camera = camera
        self._client = pb.connect(pb.DIRECT)
        original = urdf_path()
        pb.setAdditionalSearchPath(str(original.parents[3]), physicsClientId=self._client)
        with _quiet_fds():
            self._body = pb.loadURDF(
                str(_colored_urdf(appearance.color)), useFixedBase=True, flags=pb.URDF_MERGE_FIXED_LINKS, physicsClientId=self._client
            )
        index = {pb.getJointInfo(self._body, j, physicsClientId=self._client)[1].decode(): j for j in range(pb.getNumJoints(self._body, physicsClientId=self._client))}
        missing = [n for n in JOINT_NAMES if n not in index]
        if missing:
            raise RuntimeError(f"the iCub URDF lacks joints {missing}; is icub-models==3.2.0 installed?")
        self._joints = [index[n] for n in JOINT_NAMES]
        self._posture = REST_POSTURE.copy()
        self._view, self._projection = self._matrices(camera)
        self.set_posture(REST_POSTURE)

    def _matrices(self, cam: Camera) -> tuple[list[float], list[float]]:
        eye = np.add(cam.eye, cam.offset).tolist()
        target = np.add(cam.target, cam.offset).tolist()
        view = self._pb.computeViewMatrix(eye, target, [0.0, 0.0, 1.0], physicsClientId=self._client)
        proj = self._pb.computeProjectionMatrixFOV(cam.fov_deg, 1.0, 0.05, 10.0, physicsClientId=self._client)
        return view, proj

    @property
    def posture(self) -> np.ndarray:
        """The current posture (10 angles in degrees, paper order); a copy."""
        return self._posture.copy()

    def named_posture(self) -> dict[str, float]:
        """The current angle of each joint, by name: ``{'r_shoulder_pitch': ..., ...}``."""
        return dict(zip(JOINT_NAMES, self._posture.tolist()))

    def set_posture(self, posture: Sequence[float] | np.ndarray) -> np.ndarray:
        """Take ``posture`` at once (degrees, paper order), clamped into the paper's ranges.

        Returns:
            The posture actually taken (after clamping).

        Raises:
            ValueError: not 10 finite angles.
        """
        p = as_posture(posture)
        for joint, angle in zip(self._joints, np.deg2rad(p)):
            self._pb.resetJointState(self._body, joint, float(angle), physicsClientId=self._client)
        self._posture = p
        return p.copy()

    def move_to(self, goal: Sequence[float] | np.ndarray, step_deg: float = 3.0) -> Iterator[np.ndarray]:
        """Move smoothly to ``goal``: take and yield each intermediate posture.

        The path is a straight line in joint space, cut into equal steps so
        that no joint moves more than ``step_deg`` degrees a step; the last
        posture yielded is the (clamped) goal. Nothing is yielded if the robot
        is already there.
        """
        if not step_deg > 0:
            raise ValueError(f"step_deg must be > 0, got {step_deg}")
        start, end = self._posture.copy(), as_posture(goal)
        steps = int(np.ceil(np.max(np.abs(end - start)) / step_deg - 1e-9))
        for i in range(1, steps + 1):
            yield self.set_posture(start + (end - start) * (i / steps))

    def render(self) -> np.ndarray:
        """The camera's image of the robot: (size, size, 3) uint8 RGB, mirrored if the camera is."""
        pb, size = self._pb, self.camera.size
        _, _, rgba, _, seg = pb.getCameraImage(
            size, size, self._view, self._projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=self._client
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()
        background = np.asarray(seg).reshape(size, size) < 0
        image[background] = np.round(np.array(self.appearance.background) * 255).astype(np.uint8)
        if self.camera.mirror:
            image = np.ascontiguousarray(image[:, ::-1])
        return image

    def close(self) -> None:
        """Disconnect the simulator client (idempotent)."""
        if self._client is not None and self._pb.isConnected(self._client):
            self._pb.disconnect(self._client)
        self._client = None  # type: ignore[assignment]

    def __enter__(self) -> "Robot":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
