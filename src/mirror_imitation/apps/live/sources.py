"""What the imitator watches in phase 2 instead of the twin: a video file or a webcam (OpenCV).

:func:`parse_source` reads ``--source`` (``twin``, ``webcam[:N]`` or
``video FILE``); :func:`open_source` opens it and reads its first frame
before the run starts, so a missing file, a file that is not a video or an
unreachable webcam is a one-line error before anything is written.
:class:`FrameSource` gives RGB frames centre-cropped to a square and resized
to the camera's size, as the encoder needs. :class:`SourceAgent` is the
phase-2 camera of such a source; :func:`write_clip` makes a lossless clip
of a body's renders (a stand-in for a person in the tests).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.messages import CameraFrame
from mirror_imitation.apps.live.topics import PERCEPT, TWIN_DONE, TWIN_FRAME
from mirror_imitation.sim import Body

log = logging.getLogger(__name__)

DEFAULT_FPS = 25.0
MAX_WEBCAM_INDEX = 255
"""The largest webcam index ``webcam:N`` takes (Linux numbers at most 256 video devices)."""


@dataclass(frozen=True)
class SourceSpec:
    """``kind`` (``twin``, ``webcam`` or ``video``) and its ``target`` (a webcam index or a file)."""

    kind: str = "twin"
    target: str | int | None = None

    def describe(self) -> str:
        """As the user wrote it."""
        return self.kind if self.target is None else f"{self.kind} {self.target}"


def parse_source(words: list[str] | str | None) -> SourceSpec:
    """``--source`` as a :class:`SourceSpec`: ``twin``, ``webcam``, ``webcam:N`` or ``video FILE``."""
    items = [words] if isinstance(words, str) else list(words or ["twin"])
    head = items[0]
    if head == "twin" and len(items) == 1:
        return SourceSpec()
    if head.startswith("webcam") and len(items) == 1:
        index = head.partition(":")[2] or "0"
        if not (index.isascii() and index.isdigit()) or int(index) > MAX_WEBCAM_INDEX:
            raise ValueError(
                f"--source webcam:N takes a camera index N from 0 to {MAX_WEBCAM_INDEX} (0 is the first), got {head!r}"
            )
        return SourceSpec("webcam", int(index))
    if head == "video" and len(items) == 2:
        return SourceSpec("video", items[1])
    raise ValueError(f"--source must be twin, webcam[:N] or video FILE, got {' '.join(items)!r}")


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as err:
        raise ModuleNotFoundError(
            "a webcam or video source needs OpenCV: install the live extra, pip install -e '.[live]'"
        ) from err
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except AttributeError:
        pass
    return cv2


def square(image: np.ndarray, size: int) -> np.ndarray:
    """The centre square of an RGB image, resized to ``size`` x ``size`` (uint8)."""
    from PIL import Image

    h, w = image.shape[:2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    crop = np.ascontiguousarray(image[top : top + side, left : left + side])
    if side == size:
        return crop
    return np.asarray(Image.fromarray(crop).resize((size, size), Image.Resampling.BILINEAR))


class FrameSource:
    """Frames of a video file or a webcam: RGB, centre-cropped and resized to ``size``.

    Raises (on opening):
        FileNotFoundError: the video file does not exist.
        ValueError: the file is not a video OpenCV can read, or no webcam answers at the index.
    """

    def __init__(self, spec: SourceSpec, size: int = 224) -> None:
        cv2 = _cv2()
        self.spec, self.size = spec, size
        if spec.kind == "video":
            path = Path(str(spec.target))
            if not path.is_file():
                raise FileNotFoundError(f"video file not found: {path}")
            what = f"{path} is not a video file OpenCV can read"
            target: str | int = str(path)
        elif spec.kind == "webcam":
            what = f"no webcam answers at index {spec.target} (is one connected, and may this user open /dev/video*?)"
            target = int(spec.target or 0)
        else:
            raise ValueError(f"a frame source is a webcam or a video, not {spec.kind!r}")
        try:
            self._cap = cv2.VideoCapture(target)
        except cv2.error as err:
            raise ValueError(f"{what} ({str(err).strip().splitlines()[0]})") from err
        ok, first = self._cap.read() if self._cap.isOpened() else (False, None)
        if not ok or first is None:
            self._cap.release()
            raise ValueError(what)
        self.shape = first.shape
        if min(first.shape[:2]) < 16:
            self._cap.release()
            raise ValueError(f"{spec.describe()}: frames of {first.shape[1]}x{first.shape[0]} pixels are too small")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if np.isfinite(fps) and 1.0 <= fps <= 240.0 else DEFAULT_FPS
        self._pending: np.ndarray | None = first
        self._cv2 = cv2

    def read(self) -> np.ndarray | None:
        """The next frame (RGB, ``size`` square), or None at the end of a video."""
        if self._pending is not None:
            frame, self._pending = self._pending, None
        else:
            ok, frame = self._cap.read()
            if not ok or frame is None:
                return None
        if frame.shape != self.shape:
            raise ValueError(
                f"{self.spec.describe()}: a frame of {frame.shape[1]}x{frame.shape[0]} pixels after frames of "
                f"{self.shape[1]}x{self.shape[0]}; every frame must have the same size"
            )
        return square(self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2RGB), self.size)

    def close(self) -> None:
        """Release the file or camera."""
        self._cap.release()


class SourceAgent(Agent):
    """The imitator's camera in phase 2 (and in the game's phase 1) when it watches a video or a webcam.

    It writes each frame under ``twin.frame`` every ``1/fps`` seconds; when
    ``paced`` (the simulated clock) it waits until perception took the last
    frame, so every frame of a video is imitated. At the end of a video it
    writes ``twin.done`` once the last frame was perceived.
    """

    name = "source-camera"
    reads = frozenset({PERCEPT})
    writes = frozenset({TWIN_FRAME, TWIN_DONE})

    def __init__(self, source: FrameSource, paced: bool, phases: frozenset[int] = frozenset({2})) -> None:
        self.source, self.paced, self.phases = source, paced, phases
        self.period = self.cost = 1.0 / source.fps
        self.index = 0
        self.ended = False

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """The next frame, or the end of the video."""
        percept = board.value(PERCEPT)
        perceived = -1 if percept is None or percept.frame.source != TWIN_FRAME else percept.frame.index
        if self.ended:
            return {TWIN_DONE: True} if perceived >= self.index - 1 else None
        if self.paced and self.index > 0 and perceived < self.index - 1:
            return None
        image = self.source.read()
        if image is None:
            self.ended = True
            return None
        frame = CameraFrame.of_image(TWIN_FRAME, self.index, now, image)
        self.index += 1
        return {TWIN_FRAME: frame}


def write_clip(path: str | Path, body: Body, postures: np.ndarray, fps: float = 10.0, hold: int = 1) -> int:
    """Write a lossless clip (FFV1) of ``body`` taking each posture for ``hold`` frames; the frame count."""
    cv2 = _cv2()
    size = body.camera.size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (size, size))
    if not writer.isOpened():
        raise ValueError(f"OpenCV cannot write an FFV1 video to {path}")
    n = 0
    try:
        for posture in np.atleast_2d(postures):
            body.set_posture(posture)
            frame = cv2.cvtColor(body.render(), cv2.COLOR_RGB2BGR)
            for _ in range(hold):
                writer.write(frame)
                n += 1
    finally:
        writer.release()
    return n
