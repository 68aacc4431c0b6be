"""Tests of the associative memory (mirror_imitation.memory)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import mirror_imitation
from mirror_imitation.core.memory import AssociativeMemory, softmax
from mirror_imitation.core.rules import RULES
from mirror_imitation.fileio import write_npz


def filled(
    rule: str = "dot", n: int = 20, key_dim: int = 16, value_dim: int = 3, seed: int = 0, **kw: object
) -> AssociativeMemory:
    """A memory with ``n`` random pairs."""
    rng = np.random.default_rng(seed)
    memory = AssociativeMemory(key_dim, value_dim, rule=rule, capacity=max(n, 1), **kw)  # type: ignore[arg-type]
    for k, v in zip(rng.standard_normal((n, key_dim)), rng.standard_normal((n, value_dim)), strict=True):
        memory.add(k, v)
    return memory


@pytest.mark.parametrize("rule", list(RULES))
def test_weights_are_a_distribution(rule: str) -> None:
    memory = filled(rule, d=0.5)
    queries = np.random.default_rng(1).standard_normal((7, 16))
    answers, weights = memory.query(queries)
    assert answers.shape == (7, 3) and weights.shape == (7, 20)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert (weights >= 0).all()
    np.testing.assert_allclose(answers, weights @ memory.values, rtol=1e-12)


def test_softmax_is_stable_for_huge_scores() -> None:
    weights = softmax(np.array([[1e6, 1e6 - 1.0, -1e6]]))
    assert np.isfinite(weights).all()
    np.testing.assert_allclose(weights[0], [1 / (1 + math.exp(-1)), math.exp(-1) / (1 + math.exp(-1)), 0.0])


@pytest.mark.parametrize("rule", list(RULES))
def test_batch_and_single_queries_agree_bit_for_bit(rule: str) -> None:
    memory = filled(rule, n=50, d=0.1)
    queries = np.random.default_rng(2).standard_normal((9, 16)).astype(np.float32)
    answers, weights = memory.query(queries)
    for i, q in enumerate(queries):
        answer, weight = memory.query(q)
        assert answer.shape == (3,) and weight.shape == (50,)
        assert np.array_equal(answer, answers[i]) and np.array_equal(weight, weights[i])


def test_small_d_returns_the_value_of_the_largest_dot_product() -> None:
    memory = filled("dot", n=30, d=1e-4)
    rng = np.random.default_rng(3)
    for q in rng.standard_normal((5, 16)):
        best = int(np.argmax(memory.keys.astype(np.float64) @ q))
        answer, weights = memory.query(q)
        assert int(np.argmax(weights)) == best
        np.testing.assert_allclose(answer, memory.values[best], atol=1e-9)


def test_small_d_rbf_returns_the_nearest_key() -> None:
    memory = filled("rbf", n=30, d=1e-4)
    q = np.random.default_rng(4).standard_normal(16)
    nearest = int(np.argmin(np.linalg.norm(memory.keys - q, axis=1)))
    np.testing.assert_allclose(memory.query(q)[0], memory.values[nearest], atol=1e-9)


def test_dot_rule_ignores_components_orthogonal_to_the_keys() -> None:
    memory = filled("dot", n=5, key_dim=12, d=2.0)
    keys = memory.keys.astype(np.float64)
    rng = np.random.default_rng(5)
    q, r = rng.standard_normal(12), rng.standard_normal(12)
    basis, _ = np.linalg.qr(keys.T)  # orthonormal basis of span(K)
    orthogonal = r - basis @ (basis.T @ r)
    assert np.linalg.norm(orthogonal) > 0.5
    np.testing.assert_allclose(memory.query(q + 3 * orthogonal)[0], memory.query(q)[0], rtol=1e-10, atol=1e-12)
    inside = basis[:, 0]
    assert not np.allclose(memory.query(q + 3 * inside)[0], memory.query(q)[0], atol=1e-3)


def test_eps_rule_by_hand() -> None:
    memory = AssociativeMemory(2, 1, d=1.0, eps=0.2, capacity=10)
    assert memory.would_add([1.0, 0.0], [0.0])  # empty memory
    assert memory.offer([1.0, 0.0], [0.0])
    # one pair: A(anything) = 0
    assert not memory.would_add([0.0, 1.0], [0.1])  # |0.1 - 0| <= 0.2
    assert not memory.offer([0.0, 1.0], [0.2])  # |0.2 - 0| is not > 0.2
    assert memory.offer([0.0, 1.0], [1.0])
    # A((1, 0)) = softmax([1, 0]) . [0, 1] = 1 / (1 + e) = 0.2689
    answer, weights = memory.query(np.array([1.0, 0.0]))
    np.testing.assert_allclose(answer, [1 / (1 + math.e)], rtol=1e-12)
    np.testing.assert_allclose(weights, [math.e / (1 + math.e), 1 / (1 + math.e)], rtol=1e-12)
    assert memory.would_add([1.0, 0.0], [0.0])  # 0.2689 > 0.2
    strict = AssociativeMemory(2, 1, d=1.0, eps=0.3)
    strict.add([1.0, 0.0], [0.0])
    strict.add([0.0, 1.0], [1.0])
    assert not strict.would_add([1.0, 0.0], [0.0])  # 0.2689 <= 0.3
    assert len(memory) == 2


def test_capacity() -> None:
    memory = AssociativeMemory(2, 1, d=1e-3, eps=0.1, capacity=3)
    for i in range(3):
        assert not memory.full
        assert memory.offer([math.cos(i), math.sin(i)], [10.0 * i])
    assert memory.full and len(memory) == 3
    assert not memory.offer([-1.0, -1.0], [100.0])
    with pytest.raises(RuntimeError, match="full"):
        memory.add([0.0, 1.0], [1.0])
    assert len(memory) == 3


def test_keys_and_values_are_read_only_and_typed() -> None:
    memory = filled("dot", n=4)
    assert memory.keys.dtype == np.float32 and memory.values.dtype == np.float64
    with pytest.raises(ValueError):
        memory.keys[0, 0] = 1.0
    with pytest.raises(ValueError):
        memory.values[0, 0] = 1.0


def test_cosine_with_one_key_returns_its_value() -> None:
    memory = AssociativeMemory(4, 2, rule="cosine", d=0.05)
    memory.add([1.0, 2.0, 3.0, 4.0], [0.5, -0.5])
    answer, weights = memory.query(np.array([4.0, 3.0, 2.0, 1.0]))
    np.testing.assert_array_equal(weights, [1.0])
    np.testing.assert_array_equal(answer, [0.5, -0.5])


def test_cosine_sees_past_a_common_component() -> None:
    """Keys sharing a large common offset: the offset decides the dot rule's pick, cosine finds the key."""
    rng = np.random.default_rng(6)
    offset = 100.0 * np.ones(32)
    keys = offset + rng.standard_normal((10, 32))
    values = np.arange(10, dtype=np.float64)[:, None]
    dot = AssociativeMemory(32, 1, rule="dot", d="sqrt", capacity=10)
    cosine = AssociativeMemory(32, 1, rule="cosine", d=0.02, capacity=10)
    for k, v in zip(keys, values, strict=True):
        dot.add(k, v)
        cosine.add(k, v)
    q = keys[7] + 0.01 * rng.standard_normal(32)
    assert abs(cosine.query(q)[0][0] - 7.0) < 0.05
    assert int(np.argmax(cosine.query(q)[1])) == 7
    assert int(np.argmax(dot.query(q)[1])) != 7


def test_save_load_round_trip(tmp_path: Path) -> None:
    memory = filled("cosine", n=25, d="1/n", eps=0.3, encoder="dinov2-vits14[cls]")
    path = tmp_path / "memory.npz"
    memory.save(path)
    loaded = AssociativeMemory.load(path, expected_key_dim=16, expected_encoder="dinov2-vits14[cls]")
    assert np.array_equal(loaded.keys, memory.keys) and loaded.keys.dtype == np.float32
    assert np.array_equal(loaded.values, memory.values) and loaded.values.dtype == np.float64
    assert loaded.metadata() == memory.metadata()
    meta = loaded.metadata()
    assert meta["d"] == "1/n" and meta["scale"] == 1 / 16 and meta["version"] == mirror_imitation.__version__
    queries = np.random.default_rng(7).standard_normal((4, 16))
    for a, b in zip(loaded.query(queries), memory.query(queries), strict=True):
        assert np.array_equal(a, b)
    with np.load(path, allow_pickle=False) as data:
        assert json.loads(str(data["meta"][0]))["encoder"] == "dinov2-vits14[cls]"


def test_load_checks_key_dim_and_encoder(tmp_path: Path) -> None:
    path = tmp_path / "memory.npz"
    filled("dot", n=3, key_dim=384, encoder="dinov2-vits14[cls]").save(path)
    with pytest.raises(ValueError, match=r"384.*768|768.*384"):
        AssociativeMemory.load(path, expected_key_dim=768)
    with pytest.raises(ValueError, match=r"dinov2-vits14\[cls\].*pixels:16"):
        AssociativeMemory.load(path, expected_encoder="pixels:16")


def test_load_missing_or_corrupt_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nothing\.npz"):
        AssociativeMemory.load(tmp_path / "nothing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="not a valid memory file"):
        AssociativeMemory.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, keys=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="not a valid memory file"):
        AssociativeMemory.load(other)


def test_arrays_that_disagree_with_the_metadata_are_refused_from_their_headers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A consistent file can declare gigabytes (a zip of zeros is small): its keys are refused before they are
    read, from their header, when they declare more pairs than the metadata's ``len``."""
    memory = AssociativeMemory(4, 2, capacity=3)
    memory.add(np.ones(4), np.zeros(2))
    path = tmp_path / "m.npz"
    memory.save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(path, **{**arrays, "keys": np.zeros((50, 4), np.float32)})
    from mirror_imitation.core import memoryfile

    real = memoryfile.read_npz

    def metadata_only(p: Path, names: list[str] | None = None) -> dict[str, np.ndarray]:
        assert names == ["meta"], "an array was read before its header was checked against the metadata"
        return real(p, names)

    monkeypatch.setattr(memoryfile, "read_npz", metadata_only)
    with pytest.raises(ValueError, match=r"not a valid memory file \(keys \(50, 4\), values \(1, 2\), len 1"):
        AssociativeMemory.load(path)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"d": 0}, "d must be"),
        ({"d": -1.0}, "d must be"),
        ({"d": "log"}, "'sqrt' or '1/n'"),
        ({"eps": -0.1}, "eps must be"),
        ({"capacity": 0}, "capacity must be"),
        ({"rule": "nope"}, "unknown association rule.*known: cosine, dot, rbf"),
    ],
)
def test_bad_parameters(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        AssociativeMemory(384, 2, **kwargs)  # type: ignore[arg-type]


def test_scale_resolution() -> None:
    assert AssociativeMemory(384, 2).scale == math.sqrt(384)
    assert AssociativeMemory(384, 2, d="1/n").scale == 1 / 384
    assert AssociativeMemory(384, 2, d=50).scale == 50.0
    numpy_scalars = AssociativeMemory(384, 2, d=np.float32(0.5), eps=np.float32(0.25))  # type: ignore[arg-type]
    assert numpy_scalars.scale == 0.5 and numpy_scalars.eps == 0.25
    assert json.loads(json.dumps(numpy_scalars.metadata()))["d"] == 0.5


def test_query_errors() -> None:
    memory = AssociativeMemory(384, 2)
    with pytest.raises(RuntimeError, match="empty"):
        memory.query(np.zeros(384))
    memory.add(np.ones(384), [0.0, 1.0])
    with pytest.raises(ValueError, match=r"query dimension 768.*key dimension 384"):
        memory.query(np.zeros(768))
    with pytest.raises(ValueError, match=r"shape \(384,\)"):
        memory.add(np.ones(10), [0.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        memory.add(np.full(384, np.nan), [0.0, 1.0])


@pytest.mark.parametrize("rule", ["dot", "cosine"])
def test_a_key_or_value_that_is_not_finite_is_never_stored(rule: str, tmp_path) -> None:
    memory = AssociativeMemory(4, 2, rule=rule, d=0.1, capacity=5)
    nan_key, huge_key = np.array([0.1, np.nan, 0.2, 0.3]), np.array([1e39, 0.0, 0.0, 0.0])  # 1e39: inf as float32
    for offer in (memory.add, memory.offer, memory.would_add, memory.would_add_exact):  # empty, then not
        for key in (nan_key, np.array([np.inf, 0.0, 0.0, 0.0])):
            with pytest.raises(ValueError, match="key contains NaN or infinite values; the memory stores finite keys"):
                offer(key, [0.0, 0.0])
        with pytest.raises(ValueError, match="value contains NaN or infinite values; .*posture model"):
            offer(np.ones(4), [0.0, np.nan])
        memory.add(np.arange(4.0) * (len(memory) + 1), [0.0, 1.0])
    with pytest.raises(ValueError, match="key contains NaN"):
        memory.add(huge_key, [0.0, 0.0])
    memory.add(-np.arange(4.0), [1.0, 0.0])
    assert len(memory) == 5 and np.isfinite(memory.keys).all()
    assert not memory.offer(nan_key, [0.0, 0.0])  # a full memory takes nothing, asked no question
    memory.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        keys, values, meta = z["keys"].copy(), z["values"], z["meta"]
    keys[1, 2] = np.nan
    write_npz(tmp_path / "bad.npz", keys=keys, values=values, meta=meta)
    with pytest.raises(ValueError, match=r"bad.npz is not a valid memory file \(pair 1: key contains NaN"):
        AssociativeMemory.load(tmp_path / "bad.npz")


def test_blocks_answer_each_value_block_from_its_own_key_part() -> None:
    rng = np.random.default_rng(3)
    keys, values = rng.standard_normal((12, 8)), rng.standard_normal((12, 5))
    both = AssociativeMemory(8, 5, rule="cosine", d=0.1, capacity=12, value_blocks=(2, 3))
    right = AssociativeMemory(4, 2, rule="cosine", d=0.1, capacity=12)
    left = AssociativeMemory(4, 3, rule="cosine", d=0.1, capacity=12)
    for k, v in zip(keys, values, strict=True):
        both.add(k, v)
        right.add(k[:4], v[:2])
        left.add(k[4:], v[2:])
    q = rng.standard_normal((6, 8))
    answers, weights = both.query(q)
    np.testing.assert_allclose(answers[:, :2], right.query(q[:, :4])[0], rtol=1e-12)
    np.testing.assert_allclose(answers[:, 2:], left.query(q[:, 4:])[0], rtol=1e-12)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="value_blocks"):
        AssociativeMemory(9, 5, value_blocks=(2, 3))
    with pytest.raises(ValueError, match="value_blocks"):
        AssociativeMemory(8, 5, value_blocks=(2, 2))


def test_a_block_memory_keeps_a_pair_when_any_arm_is_new() -> None:
    memory = AssociativeMemory(4, 2, rule="cosine", d=0.05, eps=0.1, capacity=10, value_blocks=(1, 1))
    memory.add([1.0, 0.0, 1.0, 0.0], [0.0, 0.0])
    assert not memory.would_add([1.0, 0.0, 1.0, 0.0], [0.05, 0.05])
    assert memory.would_add([1.0, 0.0, 1.0, 0.0], [0.0, 0.5])


def test_d_phase1_scales_the_novelty_test_only(tmp_path: Path) -> None:
    a = filled("dot", d="sqrt", eps=0.5)
    b = filled("dot", d="sqrt", eps=0.5, d_phase1=50.0)
    q = np.random.default_rng(5).standard_normal((4, 16))
    np.testing.assert_array_equal(a.query(q)[0], b.query(q)[0])
    assert b.scale_phase1 == 50.0 and a.scale_phase1 == a.scale
    mean = b.values.mean(axis=0)
    flat = b.query(q[0], scale=b.scale_phase1)[0]
    assert np.linalg.norm(flat - mean) < np.linalg.norm(b.query(q[0])[0] - mean)
    b.save(tmp_path / "m.npz")
    again = AssociativeMemory.load(tmp_path / "m.npz")
    assert again.d_phase1 == 50.0 and again.value_blocks is None


def test_rescaled_keeps_the_pairs_and_changes_only_the_scale(tmp_path: Path) -> None:
    memory = filled("cosine", d=0.05, value_blocks=(1, 2))
    copy = memory.rescaled(0.2)
    np.testing.assert_array_equal(copy.keys, memory.keys)
    np.testing.assert_array_equal(copy.values, memory.values)
    assert copy.scale == 0.2 and copy.scale_phase1 == 0.05 and copy.value_blocks == (1, 2)
    memory.save(tmp_path / "m.npz")
    assert AssociativeMemory.load(tmp_path / "m.npz").value_blocks == (1, 2)
