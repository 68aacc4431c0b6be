"""Keys that carry no pose: the one check of a stream's keys, and what the experiment does with bad ones.

An encoder (behind its focus) can give keys that say nothing about the posture:

- a **non-finite** key (a NaN or infinite feature: a broken model file, a
  division by zero). It never enters the memory: phase 1 does not store its
  pair (:class:`~mirror_imitation.experiment.phase1.Phase1Step`), and phase 2
  answers it with the mean stored value, the mean-answer baseline's posture
  (:func:`finite_answers`, flagged in the imitation's ``mean_answered``);
- a **constant** key: in some part of it (each arm's half, with per-arm keys)
  every feature is the same number, as the pixels of a blank image are. It is
  finite, so the memory reads it as it reads any key; it is counted;
- a stream whose finite keys are **all identical** (a focus that blanked every
  image): the memory cannot tell its frames apart.

Each stream (phase 1 at the mirror, the twin's stream) is counted in
``metrics.json`` under ``bad_keys`` (:func:`bad_key_metrics`) and, when a key
is bad, named in one warning that says what to try. A stream with no bad key
gives its zeros and no warning, and its run is the same bit for bit.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory

log = logging.getLogger(__name__)

CONSTANT_RTOL = 1e-6
"""A part of a key is constant when its features span at most this much of its largest magnitude
(float32 keys hold about 7 digits; the pixels of a focused image span a 255th at least)."""
NON_FINITE: Literal["non_finite"] = "non_finite"
CONSTANT: Literal["constant"] = "constant"
Fault = Literal["non_finite", "constant"]
"""What is wrong with one key (``None``: nothing)."""
STREAMS = {"phase1": "phase 1 at the mirror", "phase2": "the twin's stream"}
"""The streams of a run, by their key in ``bad_keys``, as a warning names them."""
_DONE_WITH = {
    "phase1": "their pairs were not stored",
    "phase2": "each was answered with the mean stored posture",
}


@dataclass(frozen=True)
class BadKeys:
    """The bad keys of one stream: per row, ``non_finite`` and ``constant`` (finite rows only), and whether
    the stream's finite keys are ``all_identical`` (at least two of them, every one the same)."""

    non_finite: np.ndarray
    constant: np.ndarray
    all_identical: bool

    def counts(self) -> dict[str, int]:
        """The ``bad_keys`` entry of the stream: ``frames`` checked, ``non_finite``, ``constant``, ``all_identical``."""
        return {
            "frames": int(len(self.non_finite)),
            "non_finite": int(self.non_finite.sum()),
            "constant": int(self.constant.sum()),
            "all_identical": int(self.all_identical),
        }


def _rows_and_parts(keys: np.ndarray | Sequence[np.ndarray], parts: int) -> tuple[np.ndarray, list[slice]]:
    """(N, dim) rows and the column slice of each part: ``parts`` equal blocks of an array, or the arrays of a
    sequence side by side."""
    if isinstance(keys, np.ndarray):
        rows = np.atleast_2d(keys)
        if rows.ndim != 2 or parts < 1 or rows.shape[1] % parts:
            raise ValueError(f"keys of shape {keys.shape} do not split into {parts} equal parts of (N, dim) rows")
        width = rows.shape[1] // parts
        return rows, [slice(i * width, (i + 1) * width) for i in range(parts)]
    arrays = [np.atleast_2d(np.asarray(a)) for a in keys]
    if not arrays or any(a.ndim != 2 or len(a) != len(arrays[0]) for a in arrays):
        raise ValueError("the parts of a stream's keys must be (N, dim_i) arrays of one N (e.g. one per arm)")
    ends = np.cumsum([0, *(a.shape[1] for a in arrays)])
    return np.hstack(arrays), [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True)]


def bad_keys(keys: np.ndarray | Sequence[np.ndarray], parts: int = 1) -> BadKeys:
    """Check the keys of one stream: (N, dim) rows cut into ``parts`` equal parts, or the per-arm arrays.

    A row is non-finite when any feature is NaN or infinite. A finite row is
    constant when, in any part of two features or more, every feature is the
    same number (within :data:`CONSTANT_RTOL` of the part's largest magnitude;
    an all-zero part too). The stream is all identical when it has at least
    two finite rows and they are all equal.
    """
    rows, columns = _rows_and_parts(keys, parts)
    non_finite = np.zeros(len(rows), dtype=bool)
    constant = np.zeros(len(rows), dtype=bool)
    if rows.size:
        with np.errstate(invalid="ignore", over="ignore"):  # the rows with NaN or inf are set aside
            for c in (c for c in columns if c.stop > c.start):  # NaN or inf in a part: so is its max or min
                top = rows[:, c].max(axis=1).astype(np.float64)
                bottom = rows[:, c].min(axis=1).astype(np.float64)
                non_finite |= ~(np.isfinite(top) & np.isfinite(bottom))
                if c.stop - c.start >= 2:
                    constant |= top - bottom <= CONSTANT_RTOL * np.maximum(np.abs(top), np.abs(bottom))
    constant &= ~non_finite
    finite = rows[~non_finite]
    identical = len(finite) >= 2 and bool((finite == finite[0]).all())
    return BadKeys(non_finite, constant, identical)


def key_fault(key: np.ndarray, parts: int = 1) -> Fault | None:
    """What is wrong with one key (dim,) of ``parts`` equal parts: ``"non_finite"``, ``"constant"`` or ``None``."""
    found = bad_keys(np.asarray(key).reshape(1, -1), parts)
    if found.non_finite[0]:
        return NON_FINITE
    return CONSTANT if found.constant[0] else None


def memory_parts(memory: AssociativeMemory) -> int:
    """The parts a memory's keys are read in: one per value block (each arm's, with per-arm keys)."""
    return 1 if memory.value_blocks is None else len(memory.value_blocks)


@dataclass
class KeyTally:
    """One stream's bad keys counted as its frames come (phase 1 decides one frame at a time).

    :meth:`add` takes each key with its :func:`key_fault`; :meth:`counts` is then what
    :meth:`BadKeys.counts` gives for all the keys at once.
    """

    frames: int = 0
    non_finite: int = 0
    constant: int = 0
    finite: int = 0
    first: np.ndarray | None = field(default=None, repr=False)
    varied: bool = False

    def add(self, key: np.ndarray, fault: Fault | None) -> None:
        """Count one key and its fault."""
        self.frames += 1
        if fault == NON_FINITE:
            self.non_finite += 1
            return
        if fault == CONSTANT:
            self.constant += 1
        self.finite += 1
        if self.first is None:
            self.first = np.array(key, dtype=np.float64)
        elif not self.varied and not np.array_equal(np.asarray(key, dtype=np.float64), self.first):
            self.varied = True

    def counts(self) -> dict[str, int]:
        """The ``bad_keys`` entry of the stream (see :meth:`BadKeys.counts`)."""
        identical = self.finite >= 2 and not self.varied
        return {"frames": self.frames, "non_finite": self.non_finite, "constant": self.constant,
                "all_identical": int(identical)}  # fmt: skip


def counts_json(counts: dict[str, int]) -> np.ndarray:
    """A stream's counts as a string array, for a ``.npz`` file (:func:`counts_from_json` reads it)."""
    return np.array(json.dumps(counts, sort_keys=True))


def counts_from_json(text: np.ndarray | str) -> dict[str, int]:
    """The counts :func:`counts_json` wrote; an error if they are not the four whole numbers."""
    data = json.loads(str(text))
    names = ("frames", "non_finite", "constant", "all_identical")
    if not isinstance(data, dict) or sorted(data) != sorted(names) or not all(type(data[k]) is int for k in names):
        raise ValueError(f"bad_keys must hold the whole numbers {', '.join(names)}, got {data!r}")
    return {k: data[k] for k in names}


def finite_answers(memory: AssociativeMemory, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A(q) for a key (n,) or keys (N, n), and which keys were not finite (bool, shape () or (N,)).

    A key that is not finite is answered with the mean stored value, the
    answer of the mean-answer baseline (``nmae_mean_baseline_percent``), never
    NaN. Keys that are all finite are answered by one
    :meth:`~mirror_imitation.core.memory.AssociativeMemory.query`, as they always
    were; the others do not change the answers of the finite ones (each row is
    scored on its own).
    """
    q = np.asarray(keys)
    if q.ndim not in (1, 2) or q.shape[-1] != memory.key_dim or len(memory) == 0:
        return memory.query(keys)[0], np.zeros(q.shape[:-1], dtype=bool)  # the memory's own error
    rows = q.reshape(-1, memory.key_dim)
    bad = ~np.isfinite(rows).all(axis=1)
    if not bad.any():
        return memory.query(keys)[0], bad.reshape(q.shape[:-1])
    answers = np.empty((len(rows), memory.value_dim))
    answers[bad] = memory.values.mean(axis=0)
    if not bad.all():
        answers[~bad] = memory.query(rows[~bad])[0]
    return answers.reshape(*q.shape[:-1], memory.value_dim), bad.reshape(q.shape[:-1])


def warn_bad_keys(stream: str, key_name: str, counts: dict[str, int]) -> None:
    """One warning naming ``stream`` (a key of :data:`STREAMS`), the keys and what was bad; none if nothing was."""
    said = []
    if counts["non_finite"]:
        said.append(f"{counts['non_finite']} not finite (NaN or infinite: {_DONE_WITH[stream]})")
    if counts["constant"]:
        said.append(f"{counts['constant']} constant (every feature the same number: no pose in them)")
    if counts["all_identical"]:
        said.append("every finite key the same (the memory cannot tell the frames apart)")
    if not said:
        return
    log.warning(
        "%s: of the %d keys of %s, %s; try another focus (--focus) or encoder (--encoder) "
        "(counted in metrics.json: bad_keys.%s)",
        STREAMS[stream],
        counts["frames"],
        key_name,
        "; ".join(said),
        stream,
    )


def bad_key_metrics(
    phase1: dict[str, int] | None, twin_keys: Sequence[np.ndarray] | None, memory: AssociativeMemory
) -> dict[str, dict[str, int]] | None:
    """The ``bad_keys`` metrics of a run, each stream with bad keys named in one warning.

    ``phase1``: the counts of phase 1's stream (its record's), ``twin_keys``:
    the keys the twin's stream asked, set after set (``None`` when either is
    not known, as for a phase 1 read back from an older run); ``None`` when
    neither is.
    """
    out: dict[str, dict[str, int]] = {}
    if phase1 is not None:
        out["phase1"] = dict(phase1)
    if twin_keys:
        out["phase2"] = bad_keys(np.concatenate([np.atleast_2d(k) for k in twin_keys]), memory_parts(memory)).counts()
    for stream, counts in out.items():
        warn_bad_keys(stream, memory.encoder, counts)
    return out or None
