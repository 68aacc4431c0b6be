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


class Picture:
    """A camera's image of one posture, rendered on first use and kept (thread-safe).

    A picture is a pure function of the posture, so with the simulated clock
    pictures that no agent looks at cost nothing.
    """

    def __init__(
        self,
        render: Callable[[np.ndarray], np.ndarray] | None,
        posture: np.ndarray,
        image: np.ndarray | None = None,
    ) -> None:
        self._render, self._posture, self._image = render, posture, image
        self._lock = threading.Lock()

    def get(self, what: str) -> np.ndarray:
        """The RGB uint8 image (``what`` names the frame in the error when there is none)."""
        with self._lock:
            if self._image is None:
                if self._render is None:
                    raise RuntimeError(f"{what} has no image")
                self._image = self._render(self._posture)
            return self._image


@dataclass(frozen=True)
class CameraFrame:
    """A picture: its ``index`` (per camera), the ``time`` and ``posture`` at which it was taken.

    The image is the frame's :class:`Picture`, rendered on first use. ``earlier``
    holds the camera's frames just before this one that it keeps reachable
    (oldest first, each with no ``earlier`` of its own, so the memory stays
    bounded): perception batches those it has not seen yet. ``still``: the body
    was not moving (it had reached its goal ``goal_seq``, or had none yet).
    """

    source: str
    index: int
    time: float
    posture: np.ndarray
    goal_seq: int
    picture: Picture = field(repr=False)
    earlier: tuple[CameraFrame, ...] = field(default=(), repr=False)
    still: bool = False

    @property
    def image(self) -> np.ndarray:
        """The frame's RGB uint8 image."""
        return self.picture.get(f"frame {self.index} of {self.source}")

    @classmethod
    def of_image(cls, source: str, index: int, time: float, image: np.ndarray) -> CameraFrame:
        """A frame of a given image (a video or a webcam: no posture is known)."""
        posture = np.full(10, np.nan)
        return cls(source, index, time, posture, 0, Picture(None, posture, image))


@dataclass(frozen=True)
class Percept:
    """A frame's key F(image), the ``frame`` and how many frames of its source were ``dropped`` just before it.

    ``earlier`` holds the percepts of the older frames encoded in the same
    batch (oldest first, each with no ``earlier`` of its own); :meth:`batch`
    is all of them in time order.
    """

    key: np.ndarray
    frame: CameraFrame
    dropped: int
    earlier: tuple[Percept, ...] = ()

    def batch(self) -> tuple[Percept, ...]:
        """The percepts of this step's batch in time order, this one (the newest) last."""
        return (*self.earlier, self)
