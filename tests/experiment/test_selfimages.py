"""Self-images: babbled, focused and cut as the per-arm key is, cached with a checksum, a bad file made again."""

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.experiment import selfimages as si
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

SMALL = dict(n_test=3, dataset_n=240, focus="motion:warmup=4", self_frames=6, self_res=16, step_deg=20.0)


def _config(**extra: object) -> ExperimentConfig:
    return ExperimentConfig.from_preset("imitate", **{**SMALL, **extra})


@pytest.fixture
def private_cache(linked_cache: Callable[..., Path]) -> Path:
    return linked_cache("cache")


def test_self_images_round_trip_through_the_cache_and_a_tampered_file_is_made_again(
    private_cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    pipe = build(config)
    learner = pipe.learner()
    try:
        start = learner.posture.copy()
        made = pipe.self_images(learner)
        assert np.array_equal(learner.posture, start)  # the babbling put the body back
        assert made.right.shape == made.left.shape == (6, 16, 16, 3) and made.right.dtype == np.uint8
        assert made.right_mask.shape == (6, 16, 16) and made.right_mask.dtype == bool
        assert made.postures.shape == (6, 10) and made.movement[0] == 0 and np.all(np.diff(made.movement) >= 0)
        assert made.right_mask.any() and not made.right_mask.all()  # the motion focus kept the arm, not everything
        path = si.selfimages_path(config)
        assert path.is_file()
        again = pipe.self_images(learner)
        assert again.checksum == made.checksum and again.seconds == 0.0
        for key in si.ARRAYS:
            assert np.array_equal(getattr(again, key), getattr(made, key))
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # truncated
        with caplog.at_level(logging.WARNING):
            remade = pipe.self_images(learner)
        assert remade.checksum == made.checksum and remade.seconds > 0
        assert sum("recording it again" in r.message for r in caplog.records) == 1
        with np.load(path) as npz:  # tampered: one image edited inside a well-formed file
            arrays = {k: npz[k] for k in npz.files}
        arrays["right"][0] = 0
        np.savez(path, **arrays)
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            fixed = pipe.self_images(learner)
        assert fixed.checksum == made.checksum and fixed.seconds > 0
        assert sum("recording it again" in r.message for r in caplog.records) == 1
    finally:
        learner.close()


def test_the_self_images_are_named_by_what_decides_them() -> None:
    base = si.selfimages_path(_config())
    assert si.selfimages_path(_config(t=5, d=0.5)) == base  # the memory's settings do not decide the frames
    for change in ({"self_frames": 7}, {"self_res": 32}, {"self_seed": 3}, {"self_step_deg": 10.0}, {"seed": 1}):
        assert si.selfimages_path(_config(**change)) != base, change


@pytest.mark.parametrize(
    ("frames", "message"),
    [
        (0, "must be >= 1"),
        (-5, "must be >= 1"),
        (2.5, "must be a whole number"),
        (10**7, r"would cost about .* hours of rendering and .* GB"),
    ],
)
def test_a_bad_number_of_self_images_is_refused(frames: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _config(self_frames=frames)


def test_fewer_self_images_than_pairs_are_refused() -> None:
    with pytest.raises(ValueError, match=r"must be at least t \(400\)"):
        _config(encoder="selfmodel:embed", self_frames=100)
