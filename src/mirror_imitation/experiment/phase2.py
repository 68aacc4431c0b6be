"""Phase 2 of the paper: the imitator sees an image source and takes the posture the memory answers.

An image source yields the images the imitator sees. Today it is the twin
(:class:`TwinSource`: a second body that takes each test posture in turn);
a camera or a video file are later sources of the same kind. For each image
the imitator answers v = A(F(image)), decodes o = G(v) and takes o.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from mirror_imitation.core.joints import as_postures
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.focused import encode_kept
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body, background_fraction

log = logging.getLogger(__name__)


@runtime_checkable
class ImageSource(Protocol):
    """Something the imitator can watch: an iterable of uint8 (H, W, 3) RGB images."""

    def __iter__(self) -> Iterator[np.ndarray]:
        """The images, in order."""
        ...


class TwinSource:
    """The twin robot showing ``postures`` one after the other: an :class:`ImageSource`.

    An image in which every pixel is background (the camera misses the twin)
    is reported once as a warning: the imitation of it means nothing. With
    ``masks`` every image is rendered with the renderer's robot mask, kept in
    :attr:`masks` (for the ``oracle`` focus).
    """

    def __init__(self, twin: Body, postures: np.ndarray, masks: bool = False) -> None:
        self.twin = twin
        self.postures = np.atleast_2d(postures)
        self.with_masks = masks
        self.masks: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.postures)

    def __iter__(self) -> Iterator[np.ndarray]:
        warned = False
        self.masks = []
        for posture in self.postures:
            self.twin.set_posture(posture)
            if self.with_masks:
                image, mask = self.twin.render_with_mask()
                self.masks.append(mask)
            else:
                image = self.twin.render()
            if not warned and background_fraction(image, self.twin.appearance) == 1.0:
                log.warning(
                    "the twin is not in view (camera offset %s): its image is only background; check --camera-offset",
                    self.twin.camera.offset,
                )
                warned = True
            yield image


@dataclass(frozen=True)
class Imitation:
    """What the imitator did for each image: the memory's ``answers`` (latent) and the postures ``taken``;
    behind a focus, ``keep`` is the share of each image's pixels the focus kept."""

    answers: np.ndarray
    taken: np.ndarray
    keep: np.ndarray | None = None


def answer(
    keys: np.ndarray, memory: AssociativeMemory, codec: PostureCodec, keep: np.ndarray | None = None
) -> Imitation:
    """What the memory answers for keys (N, n): the latents A(q) and the postures G(A(q)), clamped into range.

    ``keep``: the focus's keep fraction of each key's image, carried along for the metrics.
    """
    answers, _ = memory.query(keys)
    return Imitation(answers, as_postures(codec.decode(answers)), keep)


def imitate(
    source: Iterable[np.ndarray],
    imitator: Body,
    encoder: ImageEncoder,
    codec: PostureCodec,
    memory: AssociativeMemory,
    progress: Callable[[int], None] | None = None,
) -> Imitation:
    """Phase 2 for every image of ``source``: the imitator takes G(A(F(image))) for each."""
    images = []
    for image in source:
        images.append(image)
        if progress:
            progress(1)
    masks = getattr(source, "masks", None) or None
    keys, keep = encode_kept(encoder, np.stack(images), None if masks is None else np.stack(masks))
    result = answer(keys, memory, codec, keep)
    for posture in result.taken:
        imitator.set_posture(posture)
    return result
