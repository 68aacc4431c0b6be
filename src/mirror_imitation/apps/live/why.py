"""Why the memory answers what it answers: the stored pairs a query drew on, with their attention weights.

The association is attention over stored pairs, so its answer to a key q is
the weighted mean of the stored values, with weights softmax(score(q, K)).
:func:`explain` lists, for each value block of the memory (one for the whole
posture, or one per arm), the ``top`` pairs by weight with their weight and
the posture decoded from their value, and the entropy of the weights (the
uniform entropy log n beside it: near it, the query drew on everything).
:func:`thumbnail` makes the small picture of a kept frame that phase 1
keeps for this (saved as ``thumbnails.npz`` beside ``memory.npz``).
With ``--answer direct`` the memory does not answer: the self-model's own
joints do. :func:`answered_directly` is then the first block, which says so
and gives the joints the network read; the memory's blocks after it are what
the memory would have drawn on, not the answer.
"""

from __future__ import annotations

import logging
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.npzread import npz_shapes, read_npz

log = logging.getLogger(__name__)

THUMBNAIL_PX = 56
"""The side of a kept frame's thumbnail, in pixels."""
THUMBNAILS_FILE = "thumbnails.npz"
ARMS = ("right arm", "left arm")


def thumbnail(image: np.ndarray, size: int = THUMBNAIL_PX) -> np.ndarray:
    """A ``size`` x ``size`` RGB uint8 copy of ``image``."""
    from PIL import Image

    pixels = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    return np.asarray(pixels.resize((size, size), Image.Resampling.BILINEAR), dtype=np.uint8)


def save_thumbnails(path: str | Path, thumbnails: list[np.ndarray]) -> None:
    """Write the kept frames' thumbnails (one per stored pair, in memory order) atomically."""
    stack = np.stack(thumbnails) if thumbnails else np.zeros((0, THUMBNAIL_PX, THUMBNAIL_PX, 3), np.uint8)
    fileio.write_npz(path, thumbnails=stack)


def load_thumbnails(path: str | Path, pairs: int) -> list[np.ndarray]:
    """The thumbnails beside a saved memory, if the file holds one per pair (else none: they are optional).

    The header is read first: a damaged or crafted file (a shape of petabytes, a truncated zip) is one
    warning and no thumbnails, never an allocation or a traceback.
    """
    p = Path(path)
    if not p.is_file():
        return []
    try:
        shape, dtype = npz_shapes(p).get("thumbnails", ((), np.dtype(np.float64)))
        if dtype != np.uint8 or len(shape) != 4 or shape[0] != pairs or shape[1:] != (THUMBNAIL_PX, THUMBNAIL_PX, 3):
            raise ValueError(f"it holds no {pairs} thumbnails of {THUMBNAIL_PX} x {THUMBNAIL_PX} px (shape {shape})")
        stack = read_npz(p, ["thumbnails"])["thumbnails"]
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        log.warning("%s is not the thumbnails of this memory (%s); the dashboard shows no thumbnails", p, err)
        return []
    return list(stack)


def entropy(weights: np.ndarray) -> float:
    """The entropy of attention weights in nats (0: all weight on one pair; log n: uniform)."""
    w = np.asarray(weights, dtype=np.float64)
    w = w[w > 0]
    return float(-(w * np.log(w)).sum())


def _joints(block: int, blocks: int) -> list[int]:
    """The moving joints a block answers for: all of them, or one arm's."""
    if blocks != 2:
        return [int(i) for i in MOVING_DOF]
    return [int(i) for i in MOVING_DOF if (i < 5) == (block == 0)]


def explain(memory: AssociativeMemory, key: np.ndarray, postures: np.ndarray, top: int = 5) -> list[dict[str, object]]:
    """For each value block: its ``label``, ``entropy``, ``uniform`` entropy and the ``top`` pairs by weight.

    Each pair is ``{"index", "weight", "degrees"}`` (``degrees``: the moving joints of the block's arm(s)
    in ``postures[index]``, the posture decoded from the stored value). The weights of a block sum to 1
    over all pairs, so those shown sum to at most 1.
    """
    blocks = memory.block_weights(np.asarray(key, dtype=np.float64)[None], memory.scale)
    out: list[dict[str, object]] = []
    n = len(memory)
    for b, (weights, _) in enumerate(blocks):
        w = weights[0]
        order = np.argsort(-w, kind="stable")[: min(top, n)]
        joints = _joints(b, len(blocks))
        out.append(
            {
                "label": ARMS[b] if len(blocks) == 2 else "both arms" if len(blocks) == 1 else f"block {b + 1}",
                "entropy": round(entropy(w), 4),
                "uniform": round(float(np.log(n)), 4) if n else 0.0,
                "pairs": [
                    {
                        "index": int(i),
                        "weight": float(w[i]),
                        "degrees": {JOINT_NAMES[j]: round(float(postures[i, j]), 1) for j in joints},
                    }
                    for i in order
                ],
            }
        )
    return out


DIRECT_LABEL = "the self-model's own joints answered (--answer direct), not the memory"


def answered_directly(direct: Callable[[np.ndarray], np.ndarray], key: np.ndarray) -> dict[str, object]:
    """The why-block of a direct answer: its ``label``, ``direct`` True, no ``pairs``, and ``degrees``: the
    moving joints the self-model read from ``key`` (a key that is not finite is answered by the memory: the
    block says that instead)."""
    q = np.asarray(key, dtype=np.float64)
    if not np.isfinite(q).all():
        return {
            "label": "the key is not finite: the memory's mean stored posture answered",
            "direct": False,
            "pairs": [],
        }
    posture = np.asarray(direct(q[None]), dtype=np.float64)[0]
    degrees = {JOINT_NAMES[j]: round(float(posture[j]), 1) for j in MOVING_DOF}
    return {"label": DIRECT_LABEL, "direct": True, "pairs": [], "degrees": degrees}
