"""The associative memory: (image-feature key, posture-latent value) pairs read by attention.

A(q) = softmax(score(q, K) ) V, where the association rule gives the scores
(the paper's rule is ``dot``: q K^T / d; see :mod:`mirror_imitation.core.rules`).  Phase 1 of the paper adds a pair only
when the memory's current answer for its key is more than ``eps`` away from its
value (:meth:`AssociativeMemory.offer`).

Numerics and determinism: keys are stored as float32 (what the encoders give),
values as float64; every computation runs in float64 and answers are float64.
Each query row is scored on its own (a (1, n) call), because BLAS picks other
kernels for other batch shapes (measured here: a (50, n) @ K^T product differs
from the row-by-row products in the last bits).  So a batch answer equals the
single answers bit for bit, and the same pairs and queries always give the same
answers.

Blocks (an association per arm): with ``value_blocks`` = (m1, m2, ...) the
key splits into as many equal parts as there are blocks and value block i is
read by attention over key part i alone (its own weights). A pair is stored
for all blocks at once, when any block's answer is more than ``eps`` from its
value. One block (the default) is the paper's memory.

Only finite pairs are stored: adding (or offering) a key or value with a NaN
or infinite number is a ValueError, so no answer is ever made of one (the
experiment checks its keys before it offers them; see
``mirror_imitation.experiment.badkeys``).

A memory is saved to and loaded from one ``.npz`` file (:mod:`~mirror_imitation.core.memoryfile`).
"""

from __future__ import annotations

import math
from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

import mirror_imitation
from mirror_imitation.core.memoryfile import FORMAT, FORMAT_VERSION, read_memory, write_memory
from mirror_imitation.core.novelty import cosine_novelty
from mirror_imitation.core.rules import RULES

_REAL = (int, float, np.integer, np.floating)
_FINITE_ONLY = {
    "key": "the memory stores finite keys only (a NaN key carries no pose: check the encoder and its focus)",
    "value": "the memory stores finite values only (check the posture model that made it)",
}


def softmax(scores: np.ndarray) -> np.ndarray:
    """Row-wise softmax, stable (the row maximum is subtracted first)."""
    shifted = scores - scores.max(axis=-1, keepdims=True)
    weights = np.exp(shifted)
    return weights / weights.sum(axis=-1, keepdims=True)


def _finite_key(key: npt.ArrayLike) -> np.ndarray:
    """A key offered to the memory as float64; a ValueError if any of it is NaN or infinite."""
    q = np.asarray(key, dtype=np.float64)
    if not np.isfinite(q).all():
        raise ValueError(f"key contains NaN or infinite values; {_FINITE_ONLY['key']}")
    return q


def resolve_scale(d: float | str, key_dim: int) -> float:
    """The scale of the scores: a positive number, ``"sqrt"`` = sqrt(key_dim) or ``"1/n"`` = 1/key_dim."""
    if d == "sqrt":
        return math.sqrt(key_dim)
    if d == "1/n":
        return 1.0 / key_dim
    if isinstance(d, (str, bool)) or not isinstance(d, _REAL):
        raise ValueError(f"d must be a positive number, 'sqrt' or '1/n', got {d!r}")
    if not math.isfinite(d) or d <= 0:
        raise ValueError(f"d must be a positive finite number (or 'sqrt', '1/n'), got {d!r}")
    return float(d)


class AssociativeMemory:
    """Key-value memory read by attention: A(q) = softmax(score(q, K) / d) V.

    Args:
        key_dim: n, dimension of the keys (image features).
        value_dim: m, dimension of the values (posture latents).
        rule: association rule, a name in :data:`~mirror_imitation.core.rules.RULES` (``dot`` is the paper's).
        d: scale of the scores: a positive number, ``"sqrt"`` or ``"1/n"``;
            the resolved number is ``scale``.  For ``cosine``/``zcosine`` it is a
            temperature on scores in [-1, 1] (e.g. 0.05).
        eps: phase-1 accuracy: a pair is worth adding if ||v - A(k)|| > eps.
        capacity: t, the maximum number of pairs.
        encoder: name of the image encoder that made the keys (metadata).
        value_blocks: sizes of the value blocks, each read from its own equal
            part of the key (see the module docstring); None is one block.
        d_phase1: the scale of phase 1's novelty test (:meth:`would_add`); None: ``d``.
    """

    def __init__(
        self,
        key_dim: int,
        value_dim: int,
        *,
        rule: str = "dot",
        d: float | str = "sqrt",
        eps: float = 0.2,
        capacity: int = 100,
        encoder: str = "",
        value_blocks: tuple[int, ...] | None = None,
        d_phase1: float | str | None = None,
    ) -> None:
        """Create an empty memory; every parameter is validated here."""
        for label, val in (("key_dim", key_dim), ("value_dim", value_dim), ("capacity", capacity)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{label} must be an integer >= 1, got {val!r}")
        if not isinstance(rule, str) or rule not in RULES:
            RULES.get(str(rule))  # raises, listing the known rules
        if isinstance(eps, bool) or not isinstance(eps, _REAL) or not math.isfinite(eps) or eps < 0:
            raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
        if not isinstance(encoder, str):
            raise ValueError(f"encoder must be the encoder's name (a string), got {encoder!r}")
        self.key_dim, self.value_dim, self.capacity = int(key_dim), int(value_dim), int(capacity)
        blocks = (self.value_dim,) if value_blocks is None else tuple(int(b) for b in value_blocks)
        if not blocks or min(blocks) < 1 or sum(blocks) != self.value_dim or self.key_dim % len(blocks):
            raise ValueError(
                f"value_blocks {value_blocks!r} must be sizes >= 1 that sum to value_dim {self.value_dim}, "
                f"and key_dim {self.key_dim} must split into {len(blocks)} equal parts"
            )
        self.value_blocks: tuple[int, ...] | None = None if value_blocks is None else blocks
        part = self.key_dim // len(blocks)
        ends = np.cumsum((0, *blocks))
        self._slices = [
            (slice(i * part, (i + 1) * part), slice(int(ends[i]), int(ends[i + 1]))) for i in range(len(blocks))
        ]
        self.scale = resolve_scale(d, part)
        self.scale_phase1 = self.scale if d_phase1 is None else resolve_scale(d_phase1, part)
        self.rule, self.eps, self.encoder = rule, float(eps), encoder
        self.d: float | str = d if isinstance(d, str) else float(d)
        self.d_phase1: float | str | None = (
            d_phase1 if d_phase1 is None or isinstance(d_phase1, str) else float(d_phase1)
        )
        self._keys = np.zeros((0, self.key_dim), dtype=np.float32)
        self._values = np.zeros((0, self.value_dim), dtype=np.float64)
        self._keys64 = np.zeros((0, self.key_dim), dtype=np.float64)  # the keys as every rule reads them
        self._key_sq = np.zeros((0, len(blocks)), dtype=np.float64)  # each key's squared norm per block
        self._key_sum = np.zeros(self.key_dim, dtype=np.float64)  # the running sum of the keys
        self._key_dot_sum = np.zeros((0, len(blocks)), dtype=np.float64)  # k . sum per block (cosine)
        self._count = 0
        self._state: Any = None

    def __len__(self) -> int:
        """The number of stored pairs."""
        return self._count

    def __repr__(self) -> str:
        return (
            f"AssociativeMemory(key_dim={self.key_dim}, value_dim={self.value_dim}, rule={self.rule!r}, "
            f"d={self.d!r}, eps={self.eps}, capacity={self.capacity}, encoder={self.encoder!r}, "
            f"value_blocks={self.value_blocks!r}, len={len(self)})"
        )

    @property
    def full(self) -> bool:
        """Whether the memory holds ``capacity`` pairs."""
        return self._count >= self.capacity

    @property
    def keys(self) -> np.ndarray:
        """The stored keys, float32 (len, key_dim), read-only."""
        view = self._keys[: self._count]
        view.flags.writeable = False
        return view

    @property
    def values(self) -> np.ndarray:
        """The stored values, float64 (len, value_dim), read-only."""
        view = self._values[: self._count]
        view.flags.writeable = False
        return view

    def _vector(self, x: npt.ArrayLike, dim: int, what: str, dtype: type) -> np.ndarray:
        arr = np.asarray(x)
        if arr.shape != (dim,):
            raise ValueError(f"{what} must have shape ({dim},) for this memory, got shape {arr.shape}")
        with np.errstate(over="ignore"):  # a number too large for float32 is inf, refused just below
            arr = arr.astype(dtype)
        if not np.isfinite(arr).all():
            raise ValueError(f"{what} contains NaN or infinite values; {_FINITE_ONLY[what]}")
        return arr

    def add(self, key: npt.ArrayLike, value: npt.ArrayLike) -> None:
        """Store the pair (key, value) unconditionally; an error if the memory is full."""
        if self.full:
            raise RuntimeError(f"the memory is full ({self.capacity} pairs); create it with a larger capacity")
        k = self._vector(key, self.key_dim, "key", np.float32)
        v = self._vector(value, self.value_dim, "value", np.float64)
        if self._count == self._keys.shape[0]:
            extra = min(self.capacity, max(16, 2 * self._count)) - self._count
            self._keys = np.concatenate([self._keys, np.zeros((extra, self.key_dim), np.float32)])
            self._values = np.concatenate([self._values, np.zeros((extra, self.value_dim))])
            self._keys64 = np.concatenate([self._keys64, np.zeros((extra, self.key_dim))])
            self._key_sq = np.concatenate([self._key_sq, np.zeros((extra, len(self._slices)))])
            self._key_dot_sum = np.concatenate([self._key_dot_sum, np.zeros((extra, len(self._slices)))])
        k64, n = k.astype(np.float64), self._count
        self._keys[n] = k
        self._values[n] = v
        self._keys64[n] = k64
        self._key_sq[n] = [float(k64[ks] @ k64[ks]) for ks, _ in self._slices]
        self._key_sum += k64
        if self.rule == "cosine":  # what the certified novelty test reads
            for b, (ks, _) in enumerate(self._slices):
                if n:
                    self._key_dot_sum[:n, b] += self._keys64[:n, ks] @ k64[ks]
                self._key_dot_sum[n, b] = float(k64[ks] @ self._key_sum[ks])
        self._count += 1
        self._state = None

    def would_add(self, key: npt.ArrayLike, value: npt.ArrayLike) -> bool:
        """The paper's phase-1 test: ||value - A(key)|| > eps (True for an empty memory).

        A(key) is read with phase 1's scale; with blocks, any block's error counts. Under the
        ``cosine`` rule a certified test that needs no re-prepared keys decides first
        (:mod:`~mirror_imitation.core.novelty`); it leaves what is too close to ``eps`` to
        :meth:`would_add_exact`, so both keep the same pairs.
        """
        v = self._vector(value, self.value_dim, "value", np.float64)
        q = _finite_key(key)
        if self._count == 0:
            return True
        if self.rule == "cosine" and q.shape == (self.key_dim,):
            n = self._count
            stored = (self._keys64[:n], self._key_sq[:n], self._key_sum, self._key_dot_sum[:n], self._values[:n])
            decided = cosine_novelty(*stored, q, v, self._slices, self.scale_phase1, self.eps)
            if decided is not None:
                return decided
        return self.would_add_exact(key, v)

    def would_add_exact(self, key: npt.ArrayLike, value: npt.ArrayLike) -> bool:
        """The novelty test by the rule's own scores (:meth:`query`), the reference of :meth:`would_add`."""
        v = self._vector(value, self.value_dim, "value", np.float64)
        q = _finite_key(key)
        if self._count == 0:
            return True
        answer, _ = self.query(q, scale=self.scale_phase1)
        return any(bool(np.linalg.norm(v[vs] - answer[vs]) > self.eps) for _, vs in self._slices)

    def offer(self, key: npt.ArrayLike, value: npt.ArrayLike) -> bool:
        """Add the pair if the memory is not full and :meth:`would_add` holds; return whether it was added.

        A key or value with a NaN or infinite number is a ValueError (unless the memory is full).
        """
        if self.full or not self.would_add(key, value):
            return False
        self.add(key, value)
        return True

    def query(self, q: npt.ArrayLike, *, scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A(q): for q (n,) return (value (m,), weights (len,)); for q (B, n) return ((B, m), (B, len)).

        With blocks the weights are the blocks' weights averaged. ``scale``
        replaces the memory's resolved scale for this query (phase 1's test, calibration).
        """
        scale = self.scale if scale is None else float(scale)
        if self._count == 0:
            raise RuntimeError("the memory is empty: add pairs (add/offer) before querying it")
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.key_dim:
            raise ValueError(
                f"query dimension {arr.shape[-1] if arr.ndim else 'scalar'} does not match the memory's "
                f"key dimension {self.key_dim} (query shape {arr.shape}); use the same encoder as for the keys"
            )
        rows = arr[None] if arr.ndim == 1 else arr
        blocks = self.block_weights(rows, scale)
        answers = np.zeros((rows.shape[0], self.value_dim))
        weights = np.zeros((rows.shape[0], self._count))
        for w, vs in blocks:
            for i in range(rows.shape[0]):
                answers[i, vs] = w[i] @ self.values[:, vs]
            weights += w
        if len(blocks) > 1:
            weights /= len(blocks)
        return (answers[0], weights[0]) if arr.ndim == 1 else (answers, weights)

    def block_weights(self, rows: np.ndarray, scale: float) -> list[tuple[np.ndarray, slice]]:
        """For each value block, the attention weights (B, len) of key rows (B, n) and the block's value slice."""
        rule = RULES.load(self.rule)
        if self._state is None:
            keys = self._keys64[: self._count]
            self._state = [rule.prepare(keys[:, ks]) for ks, _ in self._slices]
        out = []
        for (ks, vs), state in zip(self._slices, self._state, strict=True):
            w = np.empty((rows.shape[0], self._count))
            for i in range(rows.shape[0]):
                w[i] = softmax(rule.score(rows[i : i + 1, ks], state, scale))[0]
            out.append((w, vs))
        return out

    def rescaled(self, d: float | str) -> AssociativeMemory:
        """A copy holding the same pairs, read with scale ``d`` (phase 1's scale stays)."""
        copy = AssociativeMemory(
            self.key_dim,
            self.value_dim,
            rule=self.rule,
            d=d,
            eps=self.eps,
            capacity=self.capacity,
            encoder=self.encoder,
            value_blocks=self.value_blocks,
            d_phase1=self.d if self.d_phase1 is None else self.d_phase1,
        )
        for key, value in zip(self.keys, self.values, strict=True):
            copy.add(key, value)
        return copy

    def metadata(self) -> dict[str, Any]:
        """Everything but the pairs: encoder, dimensions, rule, d and scale, eps, capacity, version."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "encoder": self.encoder,
            "key_dim": self.key_dim,
            "value_dim": self.value_dim,
            "rule": self.rule,
            "d": self.d,
            "scale": self.scale,
            "eps": self.eps,
            "capacity": self.capacity,
            "value_blocks": None if self.value_blocks is None else list(self.value_blocks),
            "d_phase1": self.d_phase1,
            "len": len(self),
            "version": mirror_imitation.__version__,
        }

    def save(self, path: str | PathLike[str]) -> None:
        """Write keys, values and metadata (a JSON string, no pickle) to a ``.npz`` file atomically."""
        write_memory(path, self.metadata(), self.keys, self.values)

    @classmethod
    def from_metadata(cls, meta: dict[str, Any]) -> AssociativeMemory:
        """An empty memory of the settings :meth:`metadata` gives (its pairs are not in it)."""
        return cls(
            meta["key_dim"],
            meta["value_dim"],
            rule=meta["rule"],
            d=meta["d"],
            eps=meta["eps"],
            capacity=meta["capacity"],
            encoder=meta["encoder"],
            value_blocks=None if meta.get("value_blocks") is None else tuple(meta["value_blocks"]),
            d_phase1=meta.get("d_phase1"),
        )

    @classmethod
    def load(
        cls,
        path: str | PathLike[str],
        *,
        expected_key_dim: int | None = None,
        expected_encoder: str | None = None,
    ) -> AssociativeMemory:
        """Read a memory written by :meth:`save`, optionally checking its key dimension and encoder.

        Every check of the file is :func:`~mirror_imitation.core.memoryfile.read_memory`'s.
        """
        return read_memory(
            path, cls.from_metadata, expected_key_dim=expected_key_dim, expected_encoder=expected_encoder
        )
