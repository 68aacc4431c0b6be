"""The certified novelty test keeps exactly the pairs the exact cosine rule keeps, without re-preparing keys."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import mirror_imitation.core.memory as memory_module
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.core.novelty import cosine_novelty
from mirror_imitation.core.rules import RULES, Rule


def _stream(dim: int, n: int, seed: int, spread: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    keys = (rng.uniform(0.3, 0.7, dim) + spread * rng.standard_normal((n, dim))).astype(np.float32)
    return keys, rng.uniform(-1.0, 1.0, (n, 10))


def _fast(memory: AssociativeMemory, key: np.ndarray, value: np.ndarray) -> bool | None:
    n = len(memory)
    stored = (memory._keys64[:n], memory._key_sq[:n], memory._key_sum, memory._key_dot_sum[:n], memory._values[:n])
    q = np.asarray(key, np.float64)
    return cosine_novelty(*stored, q, value, memory._slices, memory.scale_phase1, memory.eps)


@pytest.mark.parametrize(
    ("dim", "blocks", "d", "eps", "spread"),
    [(384, (5, 5), 0.02, 1.6, 0.2), (3072, None, 0.05, 1.8, 0.2), (64, (5, 5), 0.002, 2.0, 0.02)],
)
def test_the_fast_test_decides_as_the_exact_rule_on_every_offer(
    dim: int, blocks: tuple[int, int] | None, d: float, eps: float, spread: float
) -> None:
    keys, values = _stream(dim, 500, seed=dim, spread=spread)
    memory = AssociativeMemory(dim, 10, rule="cosine", d=d, eps=eps, capacity=500, value_blocks=blocks)
    fast_answers = 0
    for key, value in zip(keys, values, strict=True):
        exact = memory.would_add_exact(key, value)
        assert memory.would_add(key, value) == exact
        if len(memory):
            fast = _fast(memory, key, value)
            assert fast in (None, exact)
            fast_answers += fast is not None
        if exact:
            memory.add(key, value)
    assert 50 < len(memory) < 450  # eps is one that keeps some pairs and refuses others
    assert fast_answers > 0.95 * (len(keys) - 1)


def test_a_distance_at_eps_is_left_to_the_exact_rule() -> None:
    keys, values = _stream(96, 40, seed=3)
    memory = AssociativeMemory(96, 10, rule="cosine", d=0.05, eps=0.5, capacity=40)
    for key, value in zip(keys[:30], values[:30], strict=True):
        memory.add(key, value)
    answer, _ = memory.query(keys[30], scale=memory.scale_phase1)
    memory.eps = float(np.linalg.norm(values[30] - answer))
    assert _fast(memory, keys[30], values[30]) is None
    assert memory.would_add(keys[30], values[30]) is memory.would_add_exact(keys[30], values[30]) is False


def test_identical_keys_are_left_to_the_exact_rule() -> None:
    memory = AssociativeMemory(8, 10, rule="cosine", d=0.05, eps=0.1, capacity=5)
    for value in np.eye(10)[:3]:
        memory.add(np.ones(8), value)
    assert _fast(memory, np.full(8, 2.0), np.zeros(10)) is None
    assert memory.would_add(np.full(8, 2.0), np.zeros(10)) == memory.would_add_exact(np.full(8, 2.0), np.zeros(10))


def test_offers_do_not_re_prepare_the_keys(monkeypatch: pytest.MonkeyPatch) -> None:
    """Before, every add made the next novelty test prepare all t keys again (centre, normalise)."""
    prepared: list[int] = []

    class Counting:
        def __contains__(self, name: object) -> bool:
            return name in RULES

        def load(self, name: str) -> Rule:
            rule = RULES.load(name)

            def prepare(keys: np.ndarray) -> Any:
                prepared.append(len(keys))
                return rule.prepare(keys)

            return Rule(prepare, rule.score, rule.doc)

    monkeypatch.setattr(memory_module, "RULES", Counting())
    keys, values = _stream(384, 200, seed=5)
    memory = AssociativeMemory(384, 10, rule="cosine", d=0.02, eps=1.6, capacity=200, value_blocks=(5, 5))
    kept = sum(memory.offer(k, v) for k, v in zip(keys, values, strict=True))
    assert kept > 20
    assert len(prepared) <= 2 * 4  # at most a few offers too close to eps, each preparing both blocks
