"""The warm-ups a focus is fitted from: a few frames of each stream, drawn outside what is measured.

- Phase 1: W goal postures of the robot's own babbling policy at the mirror
  (its :class:`~mirror_imitation.experiment.goals.GoalChooser`), drawn from a
  random stream of their own (:func:`learner_warmup_rng`: the babbling seed
  and :data:`WARMUP_SALT`), so the babbling itself is unchanged; rendered by
  the learner body.
- Phase 2: W postures of the babbling dataset's train split (disjoint from
  the test and validation postures, :func:`twin_warmup_postures`), shown the
  way the test postures are shown (mirrored, projected or raw), rendered by
  the twin in its scene.

:func:`render_warmup` shows postures on a body and puts it back where it was,
so a warm-up never moves the stream that follows it.
"""

from __future__ import annotations

import numpy as np

from mirror_imitation.core.joints import as_postures, mirror_posture
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body

WARMUP_SALT = 0x464F4355
"""Mixed into the seeds of the warm-up draws, so they never share a random stream with what they precede."""


def _train_split(config: ExperimentConfig) -> np.ndarray:
    from mirror_imitation.posture.babbling import load_or_build

    return load_or_build(config.dataset_config()).train


def learner_warmup_rng(config: ExperimentConfig) -> np.random.Generator:
    """The random stream phase 1's warm-up goals are drawn from (its own, not the babbling's)."""
    return np.random.default_rng([WARMUP_SALT, 1, config.phase1.seed])


def twin_warmup_postures(config: ExperimentConfig, codec: PostureCodec, n: int) -> np.ndarray:
    """``n`` postures of the train split, shown as the twin shows held-out postures (mirror, projected/raw)."""
    train = _train_split(config)
    rng = np.random.default_rng([WARMUP_SALT, 2, config.phase2.test_seed])
    raw = train[rng.choice(len(train), size=n, replace=False)]
    shown = as_postures(raw) if config.phase2.twin_shows == "raw" else as_postures(codec.decode(codec.encode(raw)))
    return mirror_posture(shown) if config.phase1.mirror else shown


def render_warmup(body: Body, postures: np.ndarray, masks: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """The images (and, with ``masks``, the renderer's robot masks) of ``body`` in each posture.

    The body is put back in the posture it had.
    """
    before = body.posture
    images, found = [], []
    try:
        for posture in postures:
            body.set_posture(posture)
            if masks:
                image, mask = body.render_with_mask()  # type: ignore[attr-defined]
                found.append(mask)
            else:
                image = body.render()
            images.append(image)
    finally:
        body.set_posture(before)
    return np.stack(images), (np.stack(found) if masks else None)
