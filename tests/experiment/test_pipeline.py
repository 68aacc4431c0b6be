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


SMALL = {"encoder": "pixels:8", "n_test": 3, "t": 20, "max_frames": 30}


def test_build_makes_every_part_of_the_config_before_a_run() -> None:
    pipe = build(ExperimentConfig.from_preset("paper", **SMALL))
    assert pipe.encoder.name == "pixels:8" and pipe.encoder.dim == 8 * 8 * 3
    assert pipe.key_name == "pixels:8"  # no focus: the keys are named by the encoder alone
    assert pipe.test_sets.main == "heldout" and len(pipe.test_sets["heldout"].shown) == 3
    memory = pipe.new_memory()
    assert (len(memory), memory.key_dim, memory.capacity, memory.encoder) == (0, pipe.encoder.dim, 20, "pixels:8")
    per_arm = build(ExperimentConfig.from_preset("paper", **SMALL, per_arm=True, posture_model="identity"))
    assert per_arm.encoder.dim == 2 * pipe.encoder.dim  # one key per image half


def test_build_checks_the_files_a_run_reads_before_it_builds_anything(tmp_path) -> None:
    missing = tmp_path / "nope.npy"
    with pytest.raises((ValueError, FileNotFoundError), match="nope.npy"):
        build(ExperimentConfig.from_preset("paper", **SMALL, postures_file=str(missing)))


def test_the_learner_sees_itself_in_the_mirror_and_the_twin_through_the_imitators_camera() -> None:
    pipe = build(ExperimentConfig.from_preset("paper", **SMALL, camera_offset=(0.0, 0.02, 0.0), color="blue"))
    learner, twin = pipe.learner(), pipe.twin()
    try:
        assert learner.camera.mirror is True and twin.camera.mirror is False
        assert tuple(twin.camera.offset) == (0.0, 0.02, 0.0) and tuple(learner.camera.offset) == (0.0, 0.0, 0.0)
        assert twin.appearance.color != learner.appearance.color
    finally:
        learner.close()
        twin.close()
    unmirrored = build(ExperimentConfig.from_preset("paper", **SMALL, mirror=False)).learner()
    try:
        assert unmirrored.camera.mirror is False
    finally:
        unmirrored.close()


def test_the_twins_keys_are_recorded_once_then_read_from_the_key_cache(linked_cache, monkeypatch) -> None:
    linked_cache("cache")
    pipe = build(ExperimentConfig.from_preset("paper", **SMALL))
    assert pipe.cached_twin() is None
    seen: list[int] = []
    made = pipe.twin_recording(progress=seen.append, cache=True)
    n_shown = pipe.test_sets.n_shown
    assert sum(seen) == n_shown and set(made.keys) == set(pipe.test_sets)

    def no_render() -> None:
        raise AssertionError("the twin was built although its keys are in the cache")

    monkeypatch.setattr(pipe, "twin", no_render)
    again: list[int] = []
    read = pipe.twin_recording(progress=again.append, cache=True)
    assert again == [n_shown]  # the progress is told every image at once
    for key in pipe.test_sets:
        np.testing.assert_array_equal(read.keys[key], made.keys[key])
    np.testing.assert_array_equal(pipe.twin_keys(cache=True)["heldout"], made.keys["heldout"])
    with pytest.raises(AssertionError, match="although its keys are in the cache"):
        pipe.twin_recording(cache=False)  # without the cache the twin is rendered again
