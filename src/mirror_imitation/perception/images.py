"""Images as the encoders take them: checking, resizing and loading uint8 RGB arrays."""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from pathlib import Path

import numpy as np

from mirror_imitation.fileio import open_image


def as_image_batch(images: np.ndarray) -> np.ndarray:
    """Check and return images as a uint8 (N, H, W, 3) array; a (H, W, 3) image becomes N=1."""
    arr = np.asarray(images)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"expected RGB images of shape (N, H, W, 3) or (H, W, 3), got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise TypeError(
            f"expected uint8 images (0..255), got dtype {arr.dtype}; convert with "
            "np.clip(images, 0, 255).astype(np.uint8)"
        )
    return arr


def resize_images(images: np.ndarray, size: tuple[int, int], resample: str = "bilinear") -> np.ndarray:
    """Resize uint8 (N, H, W, 3) images to ``size`` = (height, width) with PIL.

    Images that already have that size are returned unchanged (no resampling).
    """
    from PIL import Image

    batch = as_image_batch(images)
    height, width = size
    if batch.shape[1:3] == (height, width):
        return batch
    mode = {"bilinear": Image.Resampling.BILINEAR, "box": Image.Resampling.BOX}[resample]
    out = np.empty((batch.shape[0], height, width, 3), dtype=np.uint8)
    for i, image in enumerate(batch):
        out[i] = np.asarray(Image.fromarray(image).resize((width, height), mode))
    return out


def load_images(paths: Sequence[str | PathLike[str]], *, size: int | None = None) -> np.ndarray:
    """Load image files as one uint8 (N, H, W, 3) RGB array.

    Args:
        paths: image files (any format PIL reads; alpha and greyscale become RGB).
        size: if given, every image is resized (PIL bilinear) to size x size;
            if ``None``, all images must have the same size.

    Raises:
        FileNotFoundError: a path does not exist.
        ValueError: a file is not an image, or sizes differ and ``size`` is None.
    """
    from PIL import Image, UnidentifiedImageError

    if not paths:
        raise ValueError("load_images needs at least one image path")
    arrays: list[np.ndarray] = []
    for path in paths:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"image file not found: {p}")
        try:
            with open_image(p) as image:
                rgb = image.convert("RGB")
                if size is not None:
                    rgb = rgb.resize((size, size), Image.Resampling.BILINEAR)
                arrays.append(np.asarray(rgb, dtype=np.uint8))
        except UnidentifiedImageError as err:
            raise ValueError(f"{p} is not an image file PIL can read") from err
        except OSError as err:
            raise ValueError(f"{p} could not be read as an image ({err}); is the file truncated or damaged?") from err
        if arrays[-1].shape != arrays[0].shape:
            raise ValueError(
                f"images differ in size: {paths[0]} is {arrays[0].shape[1]}x{arrays[0].shape[0]}, "
                f"{p} is {arrays[-1].shape[1]}x{arrays[-1].shape[0]}; pass size=224 to resize all"
            )
    return np.stack(arrays)
