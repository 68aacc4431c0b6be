"""Key quality without the readout (mirror_imitation.experiment.keyquality)."""

from __future__ import annotations

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.keyquality import joint_blocks, key_quality, spearman
from mirror_imitation.posture.codec import IdentityCodec


def _memory(keys: np.ndarray, postures: np.ndarray, codec: IdentityCodec, per_arm: bool) -> AssociativeMemory:
    values = codec.encode(postures)
    blocks = codec.arm_blocks if per_arm else None
    memory = AssociativeMemory(
        keys.shape[1], values.shape[1], rule="cosine", d=0.02, capacity=len(keys), value_blocks=blocks
    )
    for k, v in zip(keys, values, strict=True):
        memory.add(k, v)
    return memory


def test_spearman_is_one_for_a_monotone_map_and_minus_one_reversed() -> None:
    x = np.linspace(0, 1, 50)
    assert spearman(x, x**3) == 1.0 and spearman(x, -x) == -1.0 and spearman(x, np.zeros(50)) == 0.0


def test_a_key_that_is_the_posture_is_perfect_and_a_random_key_is_not() -> None:
    codec = IdentityCodec()
    rng = np.random.default_rng(0)
    postures = codec.decode(rng.uniform(-1, 1, (60, codec.latent_dim)))
    truth = postures[:10]
    for per_arm in (False, True):
        good = key_quality(_memory(postures, postures, codec, per_arm), codec, truth, truth)
        assert good["nearest_key_nmae_percent"] == 0.0 == good["joint_oracle_nmae_percent"]
        assert good["rank_correlation"] > 0.5
        noise = rng.normal(size=(60, 40))
        bad = key_quality(_memory(noise, postures, codec, per_arm), codec, rng.normal(size=(10, 40)), truth)
        assert bad["joint_oracle_nmae_percent"] == 0.0 < bad["nearest_key_nmae_percent"]
        assert abs(bad["rank_correlation"]) < 0.2


def test_blocks_are_the_arms_in_posture_order() -> None:
    memory = AssociativeMemory(8, 8, value_blocks=(4, 4))
    (k0, j0), (k1, j1) = joint_blocks(memory)
    assert (k0, k1) == (slice(0, 4), slice(4, 8)) and j0.tolist() == [0, 1, 2, 3, 4] and j1.tolist() == [5, 6, 7, 8, 9]
