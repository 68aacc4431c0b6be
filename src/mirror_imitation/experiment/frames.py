"""A phase-1 frame: what the robot saw and felt at one moment (shared by phase 1 and its render workers).

:func:`encode_frames` turns rendered images and their postures into frames.
With ``flip`` every image also gives its left-right flip paired with the
mirror posture (arms swapped): the robot's body is left-right symmetric and
its camera looks at it from the middle, so the flipped view of posture p is
what it would see in posture mirror(p). This doubles the views that phase 1
can choose pairs from, with no outside data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirror_imitation.core.joints import mirror_posture
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.focused import encode_kept, flipped_encoder
from mirror_imitation.posture.codec import PostureCodec


@dataclass(frozen=True)
class Frame:
    """One phase-1 observation: the ``posture`` at the frame's time, its ``value`` H(posture),
    and the ``key`` F(image) of what the robot saw; behind a focus, ``keep`` is the share of
    the image's pixels the focus kept (``None`` without one)."""

    index: int
    posture: np.ndarray
    value: np.ndarray
    key: np.ndarray
    keep: float | None = None


def encode_frames(
    start: int,
    postures: Sequence[np.ndarray],
    images: np.ndarray,
    encoder: ImageEncoder,
    codec: PostureCodec,
    flip: bool = False,
    masks: np.ndarray | None = None,
) -> list[Frame]:
    """The frames of rendered ``images`` in ``postures``, numbered from ``start``.

    With ``flip`` each frame is followed by its flipped twin (see the module docstring).
    Behind a focus (see :mod:`~mirror_imitation.perception.focused`) every
    frame also carries its keep fraction; a flipped frame is focused with the
    stream's focus mirrored. ``masks`` are the renderer's robot masks of the
    images, for a focus that reads them (``oracle``).
    """
    stack = np.stack(postures)
    keys, keep = encode_kept(encoder, images, masks)
    values = codec.encode(stack)
    if not flip:
        return [Frame(start + i, stack[i], values[i], keys[i], _at(keep, i)) for i in range(len(stack))]
    mirrored = mirror_posture(stack)
    flipped = np.ascontiguousarray(np.asarray(images)[:, :, ::-1])
    flipped_masks = None if masks is None else np.ascontiguousarray(masks[:, :, ::-1])
    flipped_keys, flipped_keep = encode_kept(flipped_encoder(encoder), flipped, flipped_masks)
    flipped_values = codec.encode(mirrored)
    out = []
    for i in range(len(stack)):
        out.append(Frame(start + 2 * i, stack[i], values[i], keys[i], _at(keep, i)))
        out.append(Frame(start + 2 * i + 1, mirrored[i], flipped_values[i], flipped_keys[i], _at(flipped_keep, i)))
    return out


def _at(keep: np.ndarray | None, i: int) -> float | None:
    return None if keep is None else float(keep[i])
