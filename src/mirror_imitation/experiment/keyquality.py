"""How well a key carries the pose, measured without the readout (``metrics.json``'s ``key_quality``).

The softmax readout can only answer well if keys that are near each other
belong to postures that are near each other. Three numbers say whether they
do, per value block (each arm, with ``per_arm``), averaged over the blocks:

- ``rank_correlation``: Spearman's rank correlation, over every pair of stored
  pairs, between the distance of their keys (under the memory's own rule:
  minus its score) and the distance of their postures (the block's joints,
  each over its range, as NMAE measures);
- ``nearest_key_nmae_percent``: the NMAE of answering each test image with
  the stored posture whose key scores highest against its key (the rule's
  own nearest key, block by block);
- ``joint_oracle_nmae_percent``: the NMAE of answering with the stored
  posture nearest the truth in joint space, block by block: the best any
  readout of this memory's pairs could do by picking one.

A key with a high rank correlation, and a nearest-key NMAE close to the
oracle's, is one the memory can read. The truth is the twin's actual
posture when the set has one (``raw``), else the target.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mirror_imitation.core.joints import N_DOF, RANGE_SPAN_DEG, nmae_per_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.core.rules import RULES
from mirror_imitation.posture.codec import PostureCodec

MAX_PAIRS = 400
"""Stored pairs beyond this are subsampled (evenly) for the rank correlation, which grows as t^2."""


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two equally long vectors (ties share their mean rank; 0 when either is
    constant)."""
    from scipy.stats import rankdata

    ra, rb = rankdata(np.asarray(a, dtype=np.float64)), rankdata(np.asarray(b, dtype=np.float64))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    norm = float(np.sqrt((ra * ra).sum() * (rb * rb).sum()))
    return float((ra * rb).sum()) / norm if norm > 0 else 0.0


def joint_blocks(memory: AssociativeMemory) -> list[tuple[slice, np.ndarray]]:
    """Per value block, its part of the key and the joints (indices) whose posture it decides.

    One block decides every joint; with one block per arm the first is the right arm's
    (joints 0-4) and the second the left arm's (5-9), as a posture is laid out.
    """
    n = 1 if memory.value_blocks is None else len(memory.value_blocks)
    part = memory.key_dim // n
    if n == 1:
        return [(slice(0, memory.key_dim), np.arange(N_DOF))]
    if n != 2:
        raise ValueError(f"key quality knows one block or one per arm, not {n} blocks")
    half = N_DOF // 2
    return [(slice(i * part, (i + 1) * part), np.arange(i * half, (i + 1) * half)) for i in range(n)]


def _posture_distances(postures: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Pairwise NMAE-like distances (upper triangle, flattened) of postures over ``joints``."""
    scaled = postures[:, joints] / RANGE_SPAN_DEG[joints]
    i, j = np.triu_indices(len(postures), k=1)
    return np.abs(scaled[i] - scaled[j]).mean(axis=1)  # type: ignore[no-any-return]


def key_quality(
    memory: AssociativeMemory, codec: PostureCodec, queries: np.ndarray, truth: np.ndarray
) -> dict[str, Any]:
    """The three numbers of the module docstring for ``queries`` (N, key_dim) whose postures are ``truth`` (N, 10)."""
    if len(memory) < 2:
        return {"rank_correlation": float("nan"), "nearest_key_nmae_percent": float("nan"),
                "joint_oracle_nmae_percent": float("nan")}  # fmt: skip
    rule = RULES.load(memory.rule)
    keys = memory.keys.astype(np.float64)
    stored = np.asarray(codec.decode(memory.values), dtype=np.float64).reshape(len(memory), N_DOF)
    q = np.asarray(queries, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    nearest, oracle = stored[:1].repeat(len(q), 0).copy(), stored[:1].repeat(len(q), 0).copy()
    rhos = []
    sample = np.unique(np.linspace(0, len(memory) - 1, min(len(memory), MAX_PAIRS)).astype(int))
    for ks, joints in joint_blocks(memory):
        state = rule.prepare(keys[:, ks])
        scores = rule.score(q[:, ks], state, 1.0)
        nearest[:, joints] = stored[np.argmax(scores, axis=1)][:, joints]
        gaps = np.abs(truth[:, None, joints] - stored[None, :, joints]) / RANGE_SPAN_DEG[joints]
        oracle[:, joints] = stored[np.argmin(gaps.mean(axis=2), axis=1)][:, joints]
        own = -rule.score(keys[sample][:, ks], state, 1.0)[:, sample]
        i, j = np.triu_indices(len(sample), k=1)
        rhos.append(spearman(own[i, j], _posture_distances(stored[sample], joints)))
    return {
        "rank_correlation": round(float(np.mean(rhos)), 6),
        "nearest_key_nmae_percent": float(nmae_per_posture(nearest, truth).mean()),
        "joint_oracle_nmae_percent": float(nmae_per_posture(oracle, truth).mean()),
    }
