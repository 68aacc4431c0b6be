"""Phase 1's novelty test without re-preparing the keys: the ``cosine`` rule expanded algebraically.

The exact ``cosine`` rule centres every key on the mean of the stored keys,
so each add changes every prepared key: the memory would re-prepare all of
them (several passes over t x n floats) before the next test. Here nothing
is re-prepared. The memory keeps the raw keys (float64), each key's squared
norm per block, the running sum S of the keys and each key's dot product
with S (kept up to date by one pass over the keys an add); with m = S / N
the mean and u the unit centred query,

    u . (k - m)   = u . k - u . m
    |k - m|^2     = |k|^2 - 2 (k . S) / N + |m|^2

so one pass over the raw keys (``K @ u``) a block gives every score.

These scores differ from the exact rule's in the last bits, so the test is
*certified*: :func:`cosine_novelty` bounds how far its error ``||v - A(k)||``
can be from the exact one (from the worst cancellation among the keys and
the values' size) and answers only when ``eps`` lies outside that band; it
returns None otherwise, and the memory then runs the exact rule. So phase 1
keeps exactly the pairs the exact rule keeps (``tests/core/test_novelty.py``
compares the two on 1,500 offers, and the golden runs hold bit for bit).
"""

from __future__ import annotations

import numpy as np

_ROUNDING = 1e-12
"""A generous bound (a few thousand float64 epsilons) on the relative rounding of one score, per unit of
conditioning."""
_WORST = 1e-3
"""A score error bound above this: the fast test gives up and the exact rule decides."""


def cosine_novelty(
    keys: np.ndarray,
    key_sq: np.ndarray,
    key_sum: np.ndarray,
    key_dot_sum: np.ndarray,
    values: np.ndarray,
    query: np.ndarray,
    value: np.ndarray,
    slices: list[tuple[slice, slice]],
    scale: float,
    eps: float,
) -> bool | None:
    """Whether some block's ``||value - A(query)|| > eps`` under the ``cosine`` rule, or None if too close to tell.

    Args:
        keys: the stored keys, float64 (N, n).
        key_sq: each key's squared norm per block (N, blocks).
        key_sum: the sum of the stored keys (n,).
        key_dot_sum: each key's dot product with ``key_sum`` per block (N, blocks).
        values: the stored values (N, m).
        query: the offered key, float64 (n,).
        value: the offered value (m,).
        slices: per block, its key slice and value slice.
        scale: the scale of the scores.
        eps: the novelty threshold.
    """
    n_keys = keys.shape[0]
    unsure = False
    for b, (ks, vs) in enumerate(slices):
        mean = key_sum[ks] / n_keys
        centred = query[ks] - mean
        q_norm = float(np.sqrt(centred @ centred))
        if q_norm <= 1e-6 * (float(np.sqrt(query[ks] @ query[ks])) + float(np.sqrt(mean @ mean)) + 1.0):
            return None
        unit = centred / q_norm
        mm = float(mean @ mean)
        sq = key_sq[:, b] - (2.0 / n_keys) * key_dot_sum[:, b] + mm
        if not sq.min() > 0.0:
            return None
        conditioning = float(((key_sq[:, b] + mm) / sq).max())
        error = _ROUNDING * conditioning * (1.0 + n_keys / 1000.0) / scale  # k . S sums n_keys updates
        if error > _WORST:
            return None
        scores = (keys[:, ks] @ unit - float(unit @ mean)) / np.sqrt(sq) / scale
        weights = np.exp(scores - scores.max())
        weights /= weights.sum()
        block_values = values[:, vs]
        distance = float(np.linalg.norm(value[vs] - weights @ block_values))
        band = 4.0 * error * float(np.abs(block_values).max(initial=0.0)) * np.sqrt(block_values.shape[1]) + 1e-12
        if distance > eps + band:
            return True
        if distance >= eps - band:
            unsure = True
    return None if unsure else False
