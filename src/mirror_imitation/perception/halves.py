"""Keys per arm: encode each half of the image on its own and put the arms' features side by side.

An association per arm (``memory.per_arm``) reads each arm's posture from
the part of the image where that arm is. The robot faces its camera, so in
an unflipped view its right arm is on the image's left; a mirror flips that.
:class:`HalvesEncoder` cuts every image into its left and right halves, each
widened by ``overlap`` of the width so that an arm reaching across the middle
stays in view, resizes each half back to the full image size, encodes both
with the inner encoder and returns ``[F(right arm's half), F(left arm's half)]``:
the right arm's features first, as in a posture.
"""

from __future__ import annotations

import numpy as np

from mirror_imitation.perception.images import as_image_batch, resize_images

DEFAULT_OVERLAP = 0.0
"""The fraction of the width each half reaches past the middle."""


class HalvesEncoder:
    """Wrap an image encoder: features of the right arm's half of the image, then of the left arm's.

    Args:
        inner: the encoder of each half (any :class:`~mirror_imitation.perception.ImageEncoder`).
        mirrored: the images are mirror views (the robot's right arm on the
            image's right); False for a front view of a robot facing the camera.
        overlap: how far (a fraction of the width) each half reaches past the middle, in [0, 0.5).
    """

    def __init__(self, inner: object, *, mirrored: bool = True, overlap: float = DEFAULT_OVERLAP) -> None:
        if not -0.4 <= overlap < 0.5:
            raise ValueError(f"overlap must be in [-0.4, 0.5), got {overlap!r}")
        self.inner = inner
        self.mirrored = bool(mirrored)
        self.overlap = float(overlap)
        self.dim: int = 2 * int(inner.dim)  # type: ignore[attr-defined]
        self.name: str = f"halves({inner.name})"  # type: ignore[attr-defined]

    def halves(self, images: np.ndarray, split: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The right arm's and the left arm's image halves, each resized to the image's size.

        ``split`` (N,) is each image's column between the arms (the body's, found
        by a focus); ``None`` cuts at the image's middle.
        """
        batch = as_image_batch(images)
        height, width = batch.shape[1:3]
        if split is None:
            cut = int(round(width * (0.5 + self.overlap)))
            left, right = batch[:, :, :cut], batch[:, :, width - cut :]
            left, right = (resize_images(np.ascontiguousarray(h), (height, width)) for h in (left, right))
        else:
            left, right = self._split(batch, np.asarray(split, dtype=np.float64))
        return (right, left) if self.mirrored else (left, right)

    def _split(self, batch: np.ndarray, split: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each image cut at its own column (widened by the overlap), both sides resized to the image's size."""
        height, width = batch.shape[1:3]
        reach = self.overlap * width
        lefts, rights = [], []
        for image, column in zip(batch, split, strict=True):
            end = int(np.clip(round(column + reach), 1, width - 1))
            start = int(np.clip(round(column - reach), 1, width - 1))
            lefts.append(resize_images(np.ascontiguousarray(image[:, :end]), (height, width))[0])
            rights.append(resize_images(np.ascontiguousarray(image[:, start:]), (height, width))[0])
        return np.stack(lefts), np.stack(rights)

    def encode(self, images: np.ndarray, split: np.ndarray | None = None) -> np.ndarray:
        """Encode uint8 (N, H, W, 3) images into (N, 2 * inner.dim) float32: right arm's half, then left's.

        ``split``: each image's column between the arms (default: the middle).
        """
        right_arm, left_arm = self.halves(images, split)
        inner = self.inner
        return np.hstack([inner.encode(right_arm), inner.encode(left_arm)]).astype(np.float32)  # type: ignore[attr-defined]

    def __repr__(self) -> str:
        return f"HalvesEncoder({self.inner!r}, mirrored={self.mirrored}, overlap={self.overlap})"
