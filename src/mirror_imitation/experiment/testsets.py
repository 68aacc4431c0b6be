"""The postures of phase 2: what the twin shows and what the imitator should take.

Mirror convention: a mirror swaps left and right, so the robot that learned
at a mirror imitates like a mirror image (it lifts its left arm when the twin
facing it lifts its right). The correct imitation of a twin in posture x is
therefore ``mirror_posture(x)``. Held-out postures x have two targets: the
projected one G(H(x)), which lies on the posture model's manifold, and the
raw x itself. The twin shows the mirror image of G(H(x)) (``twin_shows =
"projected"``, the paper's protocol) or of x (``"raw"``: the twin takes its
actual posture, and the raw metric is the imitation of what it showed).
With ``mirror=False`` phase 1 sees an unflipped front view and the targets are not mirrored.

Every run has the ``showcase`` set (the 8 postures of Fig. 2) and one main
set: ``heldout`` (postures of the babbling test split) or ``postures`` (the
user's file). :attr:`TestSets.main` names it; nothing else decides that.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import N_DOF, PAPER_RANGES_DEG, as_postures, mirror_posture
from mirror_imitation.posture.codec import PostureCodec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TestSet:
    """Postures for phase 2: what the twin ``shown``, the ``target`` the imitator should take,
    the ``raw`` babbling postures they were made from (held-out only) and their ``latents``."""

    name: str
    shown: np.ndarray
    target: np.ndarray
    raw: np.ndarray | None = None
    latents: np.ndarray | None = None
    clamped: dict[str, int] | None = None
    """For the user's postures: how many ``postures`` had angles out of the joints' ranges, and how many
    ``angles``, clamped into them (:func:`out_of_range`)."""


@dataclass(frozen=True)
class TestSets:
    """The test sets of a run by key (``showcase`` and the main one), and which one is main."""

    sets: dict[str, TestSet]
    main: str

    def __iter__(self) -> Iterator[str]:
        return iter(self.sets)

    def __getitem__(self, key: str) -> TestSet:
        return self.sets[key]

    def items(self) -> Iterator[tuple[str, TestSet]]:
        """(key, test set) pairs, showcase first."""
        return iter(self.sets.items())

    @property
    def n_shown(self) -> int:
        """The number of postures the twin shows over all sets."""
        return sum(len(s.shown) for s in self.sets.values())


MAX_POSTURES = 5000
"""The most postures a ``--postures`` file may hold: as many as ``--n-test`` draws at most (half the
babbling test split of the default dataset)."""
MAX_POSTURES_FILE_BYTES = 10_000_000
"""The largest ``--postures`` file read: :data:`MAX_POSTURES` postures take well under 2 MB of JSON."""


def _angle(value: object) -> float | None:
    """An angle of a postures file as a float, or ``None`` when it is no finite number (a bool, text, a
    400-digit integer, NaN or infinity)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        angle = float(value)
    except OverflowError:
        return None
    return angle if math.isfinite(angle) else None


def load_postures_file(path: str | Path) -> np.ndarray:
    """Read a JSON list of postures (each 10 angles in degrees, paper joint order); validated, not clamped.

    At most :data:`MAX_POSTURES` postures in a file of at most :data:`MAX_POSTURES_FILE_BYTES`
    (its size is checked before it is read).
    """
    p = Path(path)
    what = f"a JSON list of {N_DOF}-angle lists in degrees"
    if p.is_dir():
        raise ValueError(f"postures file {p} is a folder; give {what}")
    if not p.is_file():
        raise FileNotFoundError(f"postures file not found: {p} ({what})")
    data = fileio.read_json(
        p, fix=f"a postures file must be {what}, at most {MAX_POSTURES} of them", max_bytes=MAX_POSTURES_FILE_BYTES
    )
    if not isinstance(data, list) or not data or not all(isinstance(row, list) for row in data):
        raise ValueError(f"{p} must hold a non-empty JSON list of postures, each a list of {N_DOF} angles in degrees")
    if len(data) > MAX_POSTURES:
        raise ValueError(
            f"{p} holds {len(data)} postures; a postures file may hold at most {MAX_POSTURES}: split it into several runs"
        )
    for i, row in enumerate(data):
        if len(row) != N_DOF:
            raise ValueError(
                f"{p}: posture {i} has {len(row)} angles; every posture needs {N_DOF} (right arm then left arm, degrees)"
            )
        for j, angle in enumerate(row):
            if _angle(angle) is None:
                shown = json.dumps(angle)
                shown = shown if len(shown) <= 40 else f"a number of {len(shown)} characters"
                raise ValueError(
                    f"{p}: posture {i}, angle {j} is {shown}; every angle must be a finite number of degrees"
                )
    return as_postures([[_angle(a) for a in row] for row in data], clamp=False)


def out_of_range(postures: np.ndarray) -> dict[str, int]:
    """How many of (N, 10) ``postures`` (degrees) have angles outside :data:`PAPER_RANGES_DEG`, and how many angles."""
    outside = (postures < PAPER_RANGES_DEG[:, 0]) | (postures > PAPER_RANGES_DEG[:, 1])
    return {"postures": int(outside.any(axis=1).sum()), "angles": int(outside.sum())}


def _users_postures(postures_file: str, mirror: bool) -> TestSet:
    """The test set of a postures file, clamped into the joints' ranges; one warning counts what was clamped."""
    given = load_postures_file(postures_file)
    clamped = out_of_range(given)
    if clamped["angles"]:
        log.warning(
            "%s: %d of %d postures have angles outside the joints' ranges (%d angles, e.g. posture %d); the twin "
            "takes them clamped into the ranges, and the imitation is scored against the clamped postures",
            postures_file,
            clamped["postures"],
            len(given),
            clamped["angles"],
            int(np.argmax((given != as_postures(given)).any(axis=1))),
        )
    shown = as_postures(given)
    return TestSet("postures", shown, mirror_posture(shown) if mirror else shown, clamped=clamped)


def heldout_indices(n_split: int, n: int, test_seed: int) -> dict[str, np.ndarray]:
    """Indices into the babbling test split: ``test`` and ``validation`` sets of ``n`` each, never overlapping.

    One fixed partition of the split, whatever ``n``: a permutation drawn from ``test_seed`` is cut
    in halves; ``test`` is the first ``n`` of the first half and ``validation`` the first ``n`` of the
    second. So the two sets are disjoint for every ``n`` (a small validation set is never made of
    test postures), and the test set is the one earlier versions drew (``order[:n]``), bit for bit.
    """
    half = n_split // 2
    if n > half:
        raise ValueError(
            f"n_test={n} (--n-test) needs {2 * n} postures in the babbling test split, which has {n_split}; "
            f"use --n-test {half} or less"
        )
    order = np.random.default_rng(test_seed).permutation(n_split)
    return {"test": np.sort(order[:n]), "validation": np.sort(order[half : half + n])}


def _from_targets(
    name: str, targets: np.ndarray, mirror: bool, raw: np.ndarray | None = None, latents: np.ndarray | None = None
) -> TestSet:
    target = as_postures(targets)
    return TestSet(name, mirror_posture(target) if mirror else target, target, raw, latents)


def build_test_sets(
    codec: PostureCodec,
    *,
    mirror: bool,
    postures_file: str | None = None,
    split_postures: np.ndarray | None = None,
    n_test: int = 100,
    test_seed: int = 0,
    split: str = "test",
    twin_shows: str = "projected",
) -> TestSets:
    """The showcase postures and the held-out (or the user's) postures of phase 2.

    Args:
        codec: the posture codec (its showcase points; the held-out projection).
        mirror: phase 1 saw a mirror (the target is the mirrored posture).
        postures_file: the user's postures (the twin takes them as given).
        split_postures: the babbling test split, when there is no postures file.
        n_test, test_seed, split: which held-out postures (see :func:`heldout_indices`).
        twin_shows: ``projected`` (G(H(x))) or ``raw`` (x): what the twin takes for a held-out x.
    """
    showcase = codec.showcase_latents()
    sets = {"showcase": _from_targets("showcase", codec.decode(showcase), mirror, latents=showcase)}
    if postures_file:
        sets["postures"] = _users_postures(postures_file, mirror)
        return TestSets(sets, "postures")
    if split_postures is None:
        raise ValueError("held-out postures need the babbling test split (split_postures) or a postures file")
    raw = split_postures[heldout_indices(len(split_postures), n_test, test_seed)[split]]
    latents = codec.encode(raw)
    heldout = _from_targets(split, codec.decode(latents), mirror, raw=raw, latents=latents)
    if twin_shows == "raw":
        heldout = TestSet(split, mirror_posture(raw) if mirror else as_postures(raw), heldout.target, raw, latents)
    elif twin_shows != "projected":
        raise ValueError(f"twin_shows must be 'projected' or 'raw', got {twin_shows!r}")
    sets["heldout"] = heldout
    return TestSets(sets, "heldout")
