"""Phase 2 of the paper: the imitator sees an image source and takes the posture the memory answers.

An image source yields the images the imitator sees. Today it is the twin
(:class:`TwinSource`: a second body that takes each test posture in turn);
a camera or a video file are later sources of the same kind. For each image
the imitator answers v = A(F(image)), decodes o = G(v) and takes o.
:func:`twin_keys` renders and encodes the twin's images chunk by chunk (in
render worker processes when asked, while this one encodes), and
:func:`answer` turns keys into what the imitator does (a key that is not
finite is answered with the mean stored posture, never NaN: see
:mod:`~mirror_imitation.experiment.badkeys`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from itertools import islice
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from mirror_imitation.core.joints import as_postures
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.badkeys import finite_answers
from mirror_imitation.experiment.phase1 import ENCODE_CHUNK
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.focused import encode_kept
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import DEFAULT_BODY, Body, background_fraction

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import RenderWorkersOrCount

log = logging.getLogger(__name__)


@runtime_checkable
class ImageSource(Protocol):
    """Something the imitator can watch: an iterable of uint8 (H, W, 3) RGB images."""

    def __iter__(self) -> Iterator[np.ndarray]:
        """The images, in order."""
        ...


def _warn_if_out_of_view(twin: Body, image: np.ndarray) -> bool:
    """Warn (and say so) when ``image`` is only background: the camera misses the twin."""
    if background_fraction(image, twin.appearance) < 1.0:
        return False
    log.warning(
        "the twin is not in view (camera offset %s): its image is only background; check --camera-offset",
        twin.camera.offset,
    )
    return True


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
            warned = warned or _warn_if_out_of_view(self.twin, image)
            yield image


def twin_keys(
    twin: Body,
    postures: np.ndarray,
    encoder: ImageEncoder,
    *,
    render_workers: RenderWorkersOrCount = 0,
    backend: str = DEFAULT_BODY,
    progress: Callable[[int], None] | None = None,
) -> np.ndarray:
    """The keys F(image) of the twin showing each of ``postures`` (N, 10), encoded ``ENCODE_CHUNK`` at a time.

    With ``render_workers`` > 0 the images are rendered by that many
    ``backend`` processes (with the twin's appearance, camera and scene) while
    this one encodes the chunk before: the same keys bit for bit.
    """
    return twin_keys_kept(twin, postures, encoder, render_workers=render_workers, backend=backend, progress=progress)[0]


def twin_keys_kept(
    twin: Body,
    postures: np.ndarray,
    encoder: ImageEncoder,
    *,
    render_workers: RenderWorkersOrCount = 0,
    backend: str = DEFAULT_BODY,
    progress: Callable[[int], None] | None = None,
    masks: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`twin_keys` and, behind a focus, each image's keep fraction (``None`` without one).

    With ``masks`` the twin is rendered here with its robot masks, which the encoder's focus reads.
    """
    return twin_sets_kept(
        twin, [postures], encoder, render_workers=render_workers, backend=backend, progress=progress, masks=masks
    )[0]


def twin_sets_kept(
    twin: Body,
    sets: Sequence[np.ndarray],
    encoder: ImageEncoder,
    *,
    render_workers: RenderWorkersOrCount = 0,
    backend: str = DEFAULT_BODY,
    progress: Callable[[int], None] | None = None,
    masks: bool = False,
) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """:func:`twin_keys_kept` of each posture set in ``sets``, the sets shown one after the other.

    With ``render_workers`` the sets are rendered as one stream (the workers
    go on to the next set while this process encodes the end of one), each
    set still cut into its own chunks: each set's keys are those of
    :func:`twin_keys_kept` of it alone, bit for bit.
    """
    sets = [np.atleast_2d(postures) for postures in sets]
    if render_workers and not masks:
        from mirror_imitation.experiment.overlap import rendered_sets

        chunks = (
            (k, images, None)
            for k, images in rendered_sets(twin, backend, sets, chunk=ENCODE_CHUNK, workers=render_workers)
        )
        warned = False
    else:
        chunks = _rendered_here(twin, sets, masks)
        warned = True  # a TwinSource warns itself
    keys: list[list[np.ndarray]] = [[] for _ in sets]
    kept: list[list[np.ndarray]] = [[] for _ in sets]
    for k, images, chunk_masks in chunks:
        warned = warned or any(_warn_if_out_of_view(twin, image) for image in images)
        chunk_keys, chunk_keep = encode_kept(encoder, images, chunk_masks)
        keys[k].append(chunk_keys)
        if chunk_keep is not None:
            kept[k].append(chunk_keep)
        if progress:
            progress(len(images))
    return [(np.concatenate(ks), np.concatenate(kp) if kp else None) for ks, kp in zip(keys, kept, strict=True)]


def _rendered_here(
    twin: Body, sets: Sequence[np.ndarray], masks: bool
) -> Iterator[tuple[int, np.ndarray, np.ndarray | None]]:
    """(set index, images, robot masks with ``masks``) of each set's ``ENCODE_CHUNK`` chunks, rendered here."""
    for k, postures in enumerate(sets):
        shown = TwinSource(twin, postures, masks)
        source = iter(shown)
        for start in range(0, len(postures), ENCODE_CHUNK):
            images = np.stack(list(islice(source, ENCODE_CHUNK)))
            yield k, images, np.stack(shown.masks[start : start + len(images)]) if masks else None


@dataclass(frozen=True)
class Imitation:
    """What the imitator did for each image: the memory's ``answers`` (latent) and the postures ``taken``;
    behind a focus, ``keep`` is the share of each image's pixels the focus kept, and behind ``align`` the
    stream's ``alignment`` (its shift, peak and whether it fell back)."""

    answers: np.ndarray
    taken: np.ndarray
    keep: np.ndarray | None = None
    alignment: dict[str, float] | None = None
    queries: np.ndarray | None = None
    """The keys the memory was asked (N, n), for the key-quality and bad-key metrics."""
    mean_answered: np.ndarray | None = None
    """Which images (N,) had a key that was not finite and so got the mean stored value (``None``: none did)."""


def answer(
    keys: np.ndarray,
    memory: AssociativeMemory,
    codec: PostureCodec,
    keep: np.ndarray | None = None,
    alignment: dict[str, float] | None = None,
) -> Imitation:
    """What the memory answers for keys (N, n): the latents A(q) and the postures G(A(q)), clamped into range.

    A key that is not finite is answered with the mean stored value (flagged in ``mean_answered``; see
    :func:`~mirror_imitation.experiment.badkeys.finite_answers`). ``keep`` and ``alignment``: what the
    focus did to the stream, carried along for the metrics.
    """
    answers, bad = finite_answers(memory, keys)
    taken = as_postures(codec.decode(answers))
    return Imitation(answers, taken, keep, alignment, np.asarray(keys), bad if bad.any() else None)
