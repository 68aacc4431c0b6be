"""The values the live agents write on the blackboard (the names they write them under are in :mod:`.topics`)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mirror_imitation.core.joints import as_posture
from mirror_imitation.sim import Body


@dataclass(frozen=True)
class Goal:
    """Where a body should go: the ``posture``, the ``waypoints`` on the way (the last is the posture),
    the memory's ``latent`` answer it came from and the ``frame_time`` and ``frame_index`` of the frame it answers."""

    posture: np.ndarray
    waypoints: np.ndarray
    latent: np.ndarray | None = None
    frame_time: float | None = None
    frame_index: int | None = None

    @classmethod
    def to(cls, posture: np.ndarray, **kwargs: Any) -> Goal:
        """A goal reached by one straight joint-space movement."""
        p = as_posture(posture)
        return cls(p, p[None], **kwargs)


@dataclass(frozen=True)
class BodyState:
    """A body's posture, the blackboard ``seq`` of the goal it moves to (0: none) and whether it moves."""

    posture: np.ndarray
    goal_seq: int
    moving: bool


class BodyView:
    """A body and the lock that keeps one thread at a time posing and rendering it."""

    def __init__(self, body: Body) -> None:
        self.body = body
        self._lock = threading.Lock()

    def render(self, posture: np.ndarray) -> np.ndarray:
        """The camera's image of the body in ``posture``."""
        with self._lock:
            self.body.set_posture(posture)
            return self.body.render()


@dataclass
class CameraFrame:
    """A picture: its ``index`` (per camera), the ``time`` and ``posture`` at which it was taken.

    The image is rendered on first use (a picture is a pure function of the
    posture), so with the simulated clock frames that no agent looks at cost nothing.
    """

    source: str
    index: int
    time: float
    posture: np.ndarray
    goal_seq: int
    render: Callable[[np.ndarray], np.ndarray] | None = None
    _image: np.ndarray | None = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def image(self) -> np.ndarray:
        """The frame's RGB uint8 image."""
        with self._lock:
            if self._image is None:
                if self.render is None:
                    raise RuntimeError(f"frame {self.index} of {self.source} has no image")
                self._image = self.render(self.posture)
            return self._image

    @classmethod
    def of_image(cls, source: str, index: int, time: float, image: np.ndarray) -> CameraFrame:
        """A frame of a given image (a video or a webcam: no posture is known)."""
        return cls(source, index, time, np.full(10, np.nan), 0, None, image)


@dataclass(frozen=True)
class Percept:
    """A frame's key F(image), the ``frame`` and how many frames of its source were ``dropped`` before it."""

    key: np.ndarray
    frame: CameraFrame
    dropped: int
