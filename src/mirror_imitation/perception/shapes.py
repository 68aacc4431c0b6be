"""Keys made of the body's shape, not its pixels: candidates for keys whose distances follow posture distances.

A focused image holds the body's kept pixels on a white field; these
encoders turn it into a vector in which a small change of posture makes a
small change of key (a raw pixel key only changes where the old and new
silhouettes do not overlap, so two postures whose arms do not overlap are
equally far apart however far they are):

- ``silhouette:S``: the body's mask (a pixel darker than :data:`BODY_LEVEL` in
  some channel), blurred by a Gaussian of one output cell, averaged down to S x S;
- ``chamfer:S``: for every pixel, exp(-distance to the body / one cell): a
  smooth field around the silhouette, so the key distance grows with how far
  the arms moved (a chamfer distance), averaged down to S x S;
- ``hog:S``: histograms of oriented gradients of the grey image (scikit-image)
  on an S x S grid of cells, 9 orientations, blocks of 2 x 2 cells.

Each is a registered encoder (``--encoder chamfer:16``); per arm they go
through :class:`~mirror_imitation.perception.halves.HalvesEncoder` as any encoder does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mirror_imitation.perception.images import as_image_batch, resize_images

BODY_LEVEL = 245
"""A pixel whose darkest channel is below this (of 255) is body; the white field is 255."""
MAX_CELLS = 64
"""The largest S of a shape key."""
KINDS = ("silhouette", "chamfer", "hog")


def body_masks(images: np.ndarray) -> np.ndarray:
    """(N, H, W) bool: the pixels of uint8 (N, H, W, 3) images that are not the white field."""
    return np.asarray(images).min(axis=-1) < BODY_LEVEL  # type: ignore[no-any-return]


def _cells(fields: np.ndarray, size: int) -> np.ndarray:
    """(N, H, W) float fields averaged down to (N, size * size) float32."""
    n, h, w = fields.shape
    if h % size == 0 and w % size == 0:
        out = fields.reshape(n, size, h // size, size, w // size).mean(axis=(2, 4))
    else:
        scaled = np.clip(fields * 255.0, 0, 255).astype(np.uint8)
        out = resize_images(np.repeat(scaled[..., None], 3, axis=-1), (size, size), resample="box")[..., 0] / 255.0
    return out.reshape(n, size * size).astype(np.float32)  # type: ignore[no-any-return]


class ShapeEncoder:
    """One of :data:`KINDS` on an ``size`` x ``size`` grid (see the module docstring)."""

    def __init__(self, kind: str, size: int = 16) -> None:
        """Create a ``kind`` key of ``size`` x ``size`` cells (``hog``: times 9 orientations, blocks of 2 x 2)."""
        if kind not in KINDS:
            raise ValueError(f"a shape key is one of {', '.join(KINDS)}, got {kind!r}")
        if isinstance(size, bool) or not isinstance(size, int) or not 2 <= size <= MAX_CELLS:
            raise ValueError(f"{kind}:S takes a whole size S from 2 to {MAX_CELLS}, got {size!r} (e.g. {kind}:16)")
        self.kind, self.size = kind, size
        self.name = f"{kind}:{size}"
        self.dim = size * size if kind != "hog" else (size - 1) * (size - 1) * 4 * 9

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Encode uint8 (N, H, W, 3) or (H, W, 3) images into (N, dim) float32."""
        batch = as_image_batch(images)
        if self.kind == "hog":
            return self._hog(batch)
        from scipy import ndimage

        masks = body_masks(batch)
        cell = batch.shape[1] / self.size
        fields = np.empty(masks.shape, dtype=np.float64)
        for i, mask in enumerate(masks):
            if self.kind == "silhouette":
                fields[i] = ndimage.gaussian_filter(mask.astype(np.float64), sigma=cell / 2.0, mode="constant")
            elif mask.any():
                fields[i] = np.exp(-ndimage.distance_transform_edt(~mask) / cell)
            else:
                fields[i] = 0.0
        return _cells(fields, self.size)

    def _hog(self, batch: np.ndarray) -> np.ndarray:
        from skimage.feature import hog

        h = batch.shape[1]
        side = (h // self.size) * self.size
        ppc = side // self.size
        out = np.empty((len(batch), self.dim), dtype=np.float32)
        for i, image in enumerate(batch):
            grey = image[:side, :side].mean(axis=-1)
            out[i] = hog(grey, orientations=9, pixels_per_cell=(ppc, ppc), cells_per_block=(2, 2), feature_vector=True)
        return out

    def __repr__(self) -> str:
        return f"ShapeEncoder({self.kind!r}, size={self.size})"


def shape_factory(kind: str) -> Any:
    """The registry factory of shape key ``kind``: ``kind[:S]``, S defaults to 16."""

    def factory(arg: str | None, *, pooling: str, batch_size: int, **options: Any) -> ShapeEncoder:
        if options:
            raise ValueError(f"the {kind} encoder takes no options, got {sorted(options)}")
        if arg is None:
            return ShapeEncoder(kind)
        if not arg.isdigit():
            raise ValueError(f"{kind}:S needs a whole size S, got {arg!r} (e.g. {kind}:16)")
        return ShapeEncoder(kind, int(arg))

    factory.__doc__ = f"The ``{kind}[:S]`` registry entry."
    return factory


silhouette_factory = shape_factory("silhouette")
chamfer_factory = shape_factory("chamfer")
hog_factory = shape_factory("hog")
