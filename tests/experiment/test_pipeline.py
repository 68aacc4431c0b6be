"""The parts of a run as the pipeline builds them (mirror_imitation.experiment.pipeline)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from mirror_imitation.core.joints import mirror_posture
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import BODIES


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _backends() -> list[str]:
    """The iCub backends installed here (MuJoCo is an extra; importing it here would fix its GL backend too early)."""
    out = ["pybullet-icub"] + (["mujoco-icub"] if importlib.util.find_spec("mujoco") else [])
    return [b for b in out if b in BODIES]


@pytest.mark.parametrize("backend", _backends())
def test_the_clean_twin_is_what_the_mirror_shows(backend: str, codec: PostureCodec) -> None:
    """The twin in the mirror image of a posture looks like the learner's mirror image of it: same white
    background, same pixels' geometry (no one-pixel offset from the renderer's pixel centres).

    What is left (mask IoU about 0.987-0.989 unshifted, in both renderers) is the iCub's meshes, which are
    not exact mirror images of each other; a shift of one pixel either way is far worse (about 0.90).
    """
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", body=backend)
    pipeline = build(config)
    learner, twin = pipeline.learner(), pipeline.twin()
    postures = np.vstack([np.zeros((1, 10)), codec.decode(np.random.default_rng(0).uniform(-1, 1, (5, 2)))])
    unshifted, shifted = [], []
    try:
        for p in postures:
            learner.set_posture(p)
            mirror_image, mirror_mask = learner.render_with_mask()
            twin.set_posture(mirror_posture(p))
            twin_image, twin_mask = twin.render_with_mask()
            np.testing.assert_array_equal(mirror_image[0, 0], twin_image[0, 0])
            assert mirror_image[0, 0].tolist() == [255, 255, 255]
            unshifted.append(_iou(mirror_mask, twin_mask))
            shifted.append(max(_iou(mirror_mask, np.roll(twin_mask, dx, axis=1)) for dx in (-1, 1)))
    finally:
        learner.close()
        twin.close()
    assert min(unshifted) >= 0.98, unshifted
    assert min(np.subtract(unshifted, shifted)) > 0.05, (unshifted, shifted)
