"""The babbling postures: random wrist targets reached by arm-only inverse kinematics.

As in the paper: random points in the robot's vicinity are tried as wrist
targets, inverse kinematics of the arm alone (torso fixed) reaches those it
can, and the reached arm postures are combined into two-arm postures in four
modes, equally often: left arm only, right arm only, both arms symmetric,
both arms independent. The arm that does not move stays at rest.
wrist_prosup is always 0 (it does not move the wrist point).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import ARM_REST_DEG
from mirror_imitation.core.kinematics import ArmKinematics

MODES: tuple[str, ...] = ("left", "right", "symmetric", "independent")
"""The four babbling modes; a dataset's ``modes`` array holds indices into this tuple."""

FORMAT_VERSION = 1

_log = logging.getLogger(__name__)


MAX_POSTURES = 2_000_000
"""The largest babbling dataset (33 times the paper's): a bigger one takes hours to build, with no output."""


@dataclass(frozen=True)
class BabblingConfig:
    """How to build the babbling dataset.

    The target box is the authors' grid extent for the right arm, in mm in
    the iCub root frame (x backward, y to the robot's right, z up); the left
    arm's targets are mirrored in y.
    """

    n: int = 60_000
    n_test: int = 10_000
    seed: int = 0
    box_min_mm: tuple[float, float, float] = (-300.0, -60.0, -110.0)
    box_max_mm: tuple[float, float, float] = (200.0, 400.0, 470.0)
    tolerance_mm: float = 5.0
    batch: int = 20_000

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"the dataset seed must be a whole number >= 0, got {self.seed!r}")
        if self.n < 4 or self.n % 4:
            raise ValueError(f"n must be a positive multiple of 4 (the four modes equally often), got {self.n}")
        if self.n > MAX_POSTURES:
            raise ValueError(
                f"the babbling dataset takes at most {MAX_POSTURES:,} postures (the paper's has 60,000), got {self.n:,}"
            )
        if not 0 <= self.n_test < self.n:
            raise ValueError(f"n_test must be in [0, n={self.n}), got {self.n_test}")
        if any(lo >= hi for lo, hi in zip(self.box_min_mm, self.box_max_mm, strict=True)):
            raise ValueError(f"box_min_mm {self.box_min_mm} must be below box_max_mm {self.box_max_mm} in every axis")
        if self.tolerance_mm <= 0 or self.batch < 1:
            raise ValueError("tolerance_mm must be > 0 and batch >= 1")

    def key(self) -> str:
        """A short hash of the config: names the cache file."""
        text = json.dumps({**asdict(self), "format": FORMAT_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass
class BabblingDataset:
    """Two-arm postures (degrees, paper joint order), split into train and test."""

    train: np.ndarray
    test: np.ndarray
    train_modes: np.ndarray
    test_modes: np.ndarray
    config: BabblingConfig
    stats: dict[str, float] = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        """Write the dataset to ``path`` (.npz) atomically."""
        fileio.write_npz(
            path,
            train=self.train,
            test=self.test,
            train_modes=self.train_modes,
            test_modes=self.test_modes,
            meta=np.array(json.dumps({"config": asdict(self.config), "stats": self.stats, "format": FORMAT_VERSION})),
        )

    @classmethod
    def load(cls, path: str | Path) -> BabblingDataset:
        """Read a dataset written by :meth:`save`."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"no babbling dataset at {p}; build one with: mirror-imitation dataset --out {p}")
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ("train", "test", "train_modes", "test_modes")}
            cfg = meta["config"]
            config = BabblingConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()})
            stats = meta["stats"]
        except (KeyError, ValueError, TypeError, OSError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{p} is not a babbling dataset written by mirror-imitation ({err}); rebuild it") from err
        return cls(config=config, stats=stats, **arrays)


def _reach(
    kin: ArmKinematics,
    count: int,
    lo: np.ndarray,
    hi: np.ndarray,
    cfg: BabblingConfig,
    rng: np.random.Generator,
    tally: dict[str, float],
) -> np.ndarray:
    """Draw targets uniformly in the box until ``count`` are reached; the reached arm postures."""
    found: list[np.ndarray] = []
    total = 0
    while total < count:
        targets = rng.uniform(lo, hi, size=(cfg.batch, 3)) / 1000.0
        sol, err = kin.inverse(targets, tolerance_m=cfg.tolerance_mm / 1000.0)
        ok = sol[err <= cfg.tolerance_mm / 1000.0]
        tally["targets_tried"] += cfg.batch
        tally["targets_reached"] += len(ok)
        found.append(ok)
        total += len(ok)
    return np.concatenate(found)[:count]


def build_dataset(
    config: BabblingConfig = BabblingConfig(), log: Callable[[str], None] | None = None
) -> BabblingDataset:
    """Build the babbling dataset (deterministic for a given config).

    Args:
        config: sizes, seed, target box and IK tolerance.
        log: called with a progress line now and then (e.g. ``print``).
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    per_mode = config.n // 4
    lo_r, hi_r = np.array(config.box_min_mm), np.array(config.box_max_mm)
    flip = np.array([1.0, -1.0, 1.0])
    lo_l, hi_l = np.minimum(lo_r * flip, hi_r * flip), np.maximum(lo_r * flip, hi_r * flip)
    tally = {"targets_tried": 0, "targets_reached": 0}
    right = _reach(ArmKinematics("r"), 3 * per_mode, lo_r, hi_r, config, rng, tally)
    if log:
        log(f"right arm: {len(right)} postures after {tally['targets_tried']} targets")
    left = _reach(ArmKinematics("l"), 2 * per_mode, lo_l, hi_l, config, rng, tally)
    rest = np.array(ARM_REST_DEG)
    r_only, r_sym, r_ind = right[:per_mode], right[per_mode : 2 * per_mode], right[2 * per_mode :]
    l_only, l_ind = left[:per_mode], left[per_mode:]
    rest_block = np.repeat(rest[None], per_mode, axis=0)
    blocks = [
        np.hstack([rest_block, l_only]),  # left arm only
        np.hstack([r_only, rest_block]),  # right arm only
        np.hstack([r_sym, r_sym]),  # symmetric: the same angles on both arms mirror each other
        np.hstack([r_ind, l_ind]),  # independent
    ]
    postures = np.concatenate(blocks)
    modes = np.repeat(np.arange(4), per_mode)
    order = rng.permutation(config.n)
    postures, modes = postures[order], modes[order]
    n_train = config.n - config.n_test
    tally["seconds"] = round(time.perf_counter() - t0, 3)
    tally["reach_rate"] = tally["targets_reached"] / tally["targets_tried"]
    return BabblingDataset(postures[:n_train], postures[n_train:], modes[:n_train], modes[n_train:], config, tally)


def load_or_build(
    config: BabblingConfig = BabblingConfig(), cache: Path | None = None, log: Callable[[str], None] | None = None
) -> BabblingDataset:
    """The dataset for ``config`` from the cache folder, building and caching it if missing."""
    path = (cache or fileio.cache_dir()) / f"babbling-{config.key()}.npz"
    if path.is_file():
        try:
            data = BabblingDataset.load(path)
            if data.config == config:
                return data
            _log.warning("the cached babbling dataset %s was made with another config; building it again", path)
        except ValueError as err:
            _log.warning("the cached babbling dataset is damaged (%s); building it again", err)
    fileio.check_cache_file(path, "the babbling dataset")
    if log:
        log(f"building the babbling dataset (cached at {path})")
    else:
        _log.info("building the babbling dataset (cached at %s)", path)
    data = build_dataset(config, log)
    data.save(path)
    return data
