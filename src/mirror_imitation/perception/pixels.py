"""Raw pixels as features: the paper's "pixels do not work" baseline (which works here)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mirror_imitation.perception.images import resize_images

MAX_SIZE = 512
"""The largest S of ``pixels:S`` (the camera renders 224x224; more only upsamples)."""


class PixelEncoder:
    """Raw pixels as features: each image downscaled to SxS (PIL BOX), /255, flattened."""

    def __init__(self, size: int = 16) -> None:
        """Create an encoder of ``size`` x ``size`` x 3 features."""
        if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_SIZE:
            raise ValueError(f"pixels:S takes a whole size S from 1 to {MAX_SIZE}, got {size!r} (e.g. pixels:16)")
        self.size = size
        self.name = f"pixels:{size}"
        self.dim = size * size * 3

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Encode uint8 (N, H, W, 3) or (H, W, 3) images into (N, S*S*3) float32 in [0, 1]."""
        small = resize_images(images, (self.size, self.size), resample="box")
        return (small.astype(np.float32) / np.float32(255.0)).reshape(small.shape[0], self.dim)

    def __repr__(self) -> str:
        return f"PixelEncoder(size={self.size})"


def pixels_factory(arg: str | None, *, pooling: str, batch_size: int, **options: Any) -> PixelEncoder:
    """The ``pixels[:S]`` registry entry: S defaults to 16."""
    if options:
        raise ValueError(f"the pixels encoder takes no options, got {sorted(options)}")
    if arg is None:
        return PixelEncoder()
    if not arg.isdigit():
        raise ValueError(f"pixels:S needs a whole size S, got {arg!r} (e.g. pixels:16)")
    return PixelEncoder(int(arg))
