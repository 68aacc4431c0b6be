"""Self-calibration: after phase 1 the robot picks the scale d of phase 2 itself, with no outside labels.

At the mirror the robot knows its own posture in every frame, including the
frames whose pair it did not keep. So it can try scales and keep the one
whose answers are closest to what it felt:

- ``frames``: the error of A_d(k) on the keys of the frames it did not keep
  (at most :data:`MAX_FRAMES` of them, evenly spread over phase 1; a frame
  whose key is not finite is left out: it says nothing of any scale);
- ``loo``: leave-one-out on the stored pairs: each stored key is answered by
  the other pairs.

The error is the NMAE (10 DoF) between the decoded answer and the frame's
posture. The candidates are the configured scale times 2^j for j in
:data:`STEPS`; ties go to the larger scale (the smoother answer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirror_imitation.core.joints import as_postures, nmae_percent
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.posture.codec import PostureCodec

STEPS: tuple[int, ...] = tuple(range(-6, 5))
"""Powers of two that multiply the configured scale to give the candidates."""
MAX_FRAMES = 400
"""At most this many unkept frames are scored by the ``frames`` method."""


@dataclass(frozen=True)
class Calibration:
    """The scale chosen (``d``, an absolute scale) and the error of every candidate (percent NMAE)."""

    method: str
    d: float
    errors: dict[float, float]


def candidates(memory: AssociativeMemory) -> list[float]:
    """The scales tried: the memory's resolved scale times 2^j, j in :data:`STEPS`."""
    return [memory.scale * 2.0**j for j in STEPS]


def _loo_answers(memory: AssociativeMemory, scale: float) -> np.ndarray:
    """Each stored key answered by the other pairs (its own weight removed and the rest renormalised)."""
    n = len(memory)
    answers = np.zeros((n, memory.value_dim))
    for w, vs in memory.block_weights(memory.keys.astype(np.float64), scale):
        np.fill_diagonal(w, 0.0)
        total = w.sum(axis=1, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / (n - 1))
        np.fill_diagonal(w, 0.0)
        answers[:, vs] = w @ memory.values[:, vs]
    return answers


def calibrate(memory: AssociativeMemory, record: Phase1Record, codec: PostureCodec, method: str) -> Calibration:
    """Pick phase 2's scale for ``memory`` from phase 1's own frames (see the module docstring)."""
    if method not in ("frames", "loo"):
        raise ValueError(f"calibration method must be 'frames' or 'loo', got {method!r}")
    if method == "frames":
        if record.keys is None:
            raise ValueError("calibrating on frames needs the frames' keys: run phase 1 with keep_keys=True")
        unkept = np.flatnonzero(~record.kept & np.isfinite(record.keys).all(axis=1))
        if len(unkept) == 0:
            return Calibration(method, memory.scale, {})
        pick = unkept[np.linspace(0, len(unkept) - 1, min(MAX_FRAMES, len(unkept))).round().astype(int)]
        keys, postures = record.keys[pick], record.postures[pick]
    else:
        if len(memory) < 2:
            return Calibration(method, memory.scale, {})
        postures = record.postures[np.flatnonzero(record.kept)]
    errors: dict[float, float] = {}
    for scale in candidates(memory):
        answers = memory.query(keys, scale=scale)[0] if method == "frames" else _loo_answers(memory, scale)
        errors[scale] = nmae_percent(as_postures(codec.decode(answers)), postures)
    best = min(errors, key=lambda s: (round(errors[s], 9), -s))
    return Calibration(method, best, errors)
