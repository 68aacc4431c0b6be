"""Association rules: how a query is scored against the stored keys before the softmax.

A rule is a :class:`Rule`: ``prepare(keys) -> state`` runs once per key set
(cached by the memory), ``score(queries (B, n), state, scale) -> (B, N)``
gives the scores that a row softmax turns into attention weights. Rules are
registered in :data:`RULES`; add one with ``RULES.register(name, rule)`` or a
``mirror_imitation.rules`` entry point, and check it with :func:`check_rule`.

- ``dot``: the paper's q K^T / d;
- ``cosine``: the cosine of q and k after centring both on the keys' mean, / d;
- ``zcosine``: the same after standardising each feature over the keys;
- ``rbf``: -||q - k||^2 / d.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mirror_imitation.registry import Registry

_TINY = 1e-12


@dataclass(frozen=True)
class Rule:
    """An association rule: ``prepare(keys) -> state`` and ``score(queries, state, scale) -> scores``."""

    prepare: Callable[[np.ndarray], Any]
    score: Callable[[np.ndarray, Any, float], np.ndarray]
    doc: str


def unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm; (near-)zero rows stay zero."""
    norms = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.divide(x, norms, out=np.zeros_like(x), where=norms > _TINY)


def _identity(keys: np.ndarray) -> np.ndarray:
    return keys


def _dot_score(q: np.ndarray, keys: np.ndarray, scale: float) -> np.ndarray:
    return q @ keys.T / scale


def _centred_unit_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = keys.mean(axis=0)
    return mean, unit_rows(keys - mean)


def _cosine_score(q: np.ndarray, state: tuple[np.ndarray, np.ndarray], scale: float) -> np.ndarray:
    mean, unit_keys = state
    return unit_rows(q - mean) @ unit_keys.T / scale


def _rbf_prepare(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return keys, np.einsum("ij,ij->i", keys, keys)


def _rbf_score(q: np.ndarray, state: tuple[np.ndarray, np.ndarray], scale: float) -> np.ndarray:
    keys, key_sq = state
    sq_dist = np.einsum("ij,ij->i", q, q)[:, None] - 2.0 * (q @ keys.T) + key_sq[None, :]
    return -np.maximum(sq_dist, 0.0) / scale


def _zcosine_prepare(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean, std = keys.mean(axis=0), keys.std(axis=0)
    std = np.where(std > _TINY, std, 1.0)
    return mean, std, unit_rows((keys - mean) / std)


def _zcosine_score(q: np.ndarray, state: tuple[np.ndarray, np.ndarray, np.ndarray], scale: float) -> np.ndarray:
    mean, std, unit_keys = state
    return unit_rows((q - mean) / std) @ unit_keys.T / scale


DOT = Rule(_identity, _dot_score, "the paper's q K^T / d")
COSINE = Rule(_centred_unit_keys, _cosine_score, "cosine of q and k centred on the keys' mean, / d")
RBF = Rule(_rbf_prepare, _rbf_score, "Gaussian kernel: -||q - k||^2 / d")
ZCOSINE = Rule(_zcosine_prepare, _zcosine_score, "cosine after standardising each feature over the keys, / d")

RULES: Registry[Rule] = Registry("association rule", "mirror_imitation.rules")
"""Association rules by name; every rule's scores go through a row softmax."""
RULES.register("dot", DOT, doc=DOT.doc)
RULES.register("cosine", COSINE, doc=COSINE.doc)
RULES.register("rbf", RBF, doc=RBF.doc)
RULES.register("zcosine", ZCOSINE, doc=ZCOSINE.doc)


def check_rule(rule: object, *, n_keys: int = 7, key_dim: int = 5, seed: int = 0) -> None:
    """Check that ``rule`` follows the :class:`Rule` contract; the error says what to fix.

    It must be a :class:`Rule`; ``score`` must give finite (B, N) float scores
    for (B, n) queries; scoring a batch must equal scoring each row alone; and
    the same keys and queries must give the same scores.
    """
    if not isinstance(rule, Rule):
        raise TypeError(f"an association rule is a mirror_imitation.core.rules.Rule, got {type(rule).__name__}")
    rng = np.random.default_rng(seed)
    keys = rng.normal(size=(n_keys, key_dim))
    queries = rng.normal(size=(3, key_dim))
    state = rule.prepare(keys)
    scores = np.asarray(rule.score(queries, state, 1.0))
    if scores.shape != (3, n_keys):
        raise ValueError(f"score(queries (3, {key_dim}), ...) must give shape (3, {n_keys}), got {scores.shape}")
    if scores.dtype.kind != "f" or not np.isfinite(scores).all():
        raise ValueError("score must give finite floating-point scores")
    rows = np.concatenate([np.asarray(rule.score(queries[i : i + 1], state, 1.0)) for i in range(3)])
    if not np.allclose(rows, scores, rtol=1e-10, atol=1e-12):
        raise ValueError("scoring a batch of queries must equal scoring each query alone")
    again = np.asarray(rule.score(queries, rule.prepare(keys.copy()), 1.0))
    if not np.array_equal(again, scores):
        raise ValueError("the same keys and queries must give the same scores (the rule must be deterministic)")
    halved = np.asarray(rule.score(queries, state, 2.0))
    if not np.allclose(halved * 2.0, scores, rtol=1e-9, atol=1e-12):
        raise ValueError("score must divide by its scale (score(q, state, 2) == score(q, state, 1) / 2)")
