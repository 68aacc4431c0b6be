"""The mp4 files of an exported dataset: H.264 written and read with PyAV (the ``export`` extra).

A LeRobot v3.0 dataset keeps each camera's frames of many episodes in one
mp4: frame ``i`` of the file is shown at ``i / fps`` seconds, and an
episode's frames are found from its ``from_timestamp`` in the episodes table.
:class:`VideoWriter` writes such a file: H.264 (``libx264``), ``yuv420p``, a
key frame every :data:`GOP` frames (LeRobot's default, so a reader can seek
to any frame quickly), no B-frames (frames are stored in the order they are
shown) and a presentation time of exactly ``i / fps``. :func:`decoded_frames`
reads a file back: every frame's image and time.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

CODEC = "libx264"
PIX_FMT = "yuv420p"
GOP = 2
CRF = 18
"""x264's constant rate factor: 18 is visually lossless for these renders."""


def check_av() -> None:
    """Refuse, before any work, to export without PyAV or pyarrow (the message says how to install them)."""
    if importlib.util.find_spec("av") is None or importlib.util.find_spec("pyarrow") is None:
        raise ModuleNotFoundError(
            "exporting a LeRobot dataset writes mp4 videos with PyAV and parquet files with pyarrow: install the export extra, "
            "pip install -e '.[export]' (or pip install av==18.1.1 pyarrow)"
        )


class VideoWriter:
    """Frames (H, W, 3) uint8 RGB into an mp4 at ``fps``, frame ``i`` shown at ``i / fps`` s."""

    def __init__(self, path: Path, fps: int, size: tuple[int, int]) -> None:
        import av

        self.path, self.fps = path, fps
        self._container = av.open(str(path), mode="w")
        stream = self._container.add_stream(CODEC, rate=fps)
        stream.height, stream.width = size
        stream.pix_fmt = PIX_FMT
        stream.time_base = Fraction(1, fps)
        stream.options = {"crf": str(CRF), "g": str(GOP), "bf": "0"}
        self._stream = stream
        self.frames = 0

    def add(self, image: np.ndarray) -> None:
        """Append one RGB frame."""
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.frames
        frame.time_base = Fraction(1, self.fps)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def video_info(fps: int, size: tuple[int, int]) -> dict[str, Any]:
    """The ``info`` of a video feature in ``meta/info.json``, as LeRobot records it."""
    return {
        "video.height": size[0],
        "video.width": size[1],
        "video.codec": "h264",
        "video.pix_fmt": PIX_FMT,
        "video.fps": fps,
        "video.channels": 3,
        "video.g": GOP,
        "video.crf": CRF,
        "has_audio": False,
        "is_depth_map": False,
    }


@dataclass(frozen=True)
class DecodedFrame:
    """One frame read back from an mp4: its presentation time in seconds and its RGB image."""

    time: float
    image: np.ndarray


def decoded_frames(path: str | Path) -> Iterator[DecodedFrame]:
    """Every frame of an mp4, in presentation order, with its time in seconds."""
    import av

    with av.open(str(path)) as container:
        for frame in container.decode(video=0):
            yield DecodedFrame(float(frame.pts * frame.time_base), frame.to_ndarray(format="rgb24"))
