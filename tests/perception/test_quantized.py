"""Tests of the int8 DINOv2 encoder (mirror_imitation.perception.quantized)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.perception import ENCODERS, check_encoder, make_encoder, quantized, vit_files
from mirror_imitation.sim import make_body
from mirror_imitation.sim.camera import Camera


@pytest.fixture(scope="module")
def renders() -> np.ndarray:
    """Four renders of the iCub in different postures (what the encoder sees in a run)."""
    body = make_body(camera=Camera(mirror=True))
    rng = np.random.default_rng(3)
    images = []
    try:
        for _ in range(4):
            body.set_posture(rng.uniform(-60, 60, 10))
            images.append(body.render())
    finally:
        body.close()
    return np.stack(images)


def test_int8_encoder_follows_the_contract_and_is_registered() -> None:
    assert "dinov2-vits14-int8" in ENCODERS
    encoder = make_encoder("dinov2-vits14-int8", batch_size=8)
    check_encoder(encoder)
    assert encoder.name == "dinov2-vits14-int8[cls]" and encoder.dim == 384
    assert encoder.batch_size == 1  # dynamic scales would couple the images of a batch


def test_int8_features_are_near_fp32_but_not_equal(renders: np.ndarray) -> None:
    int8 = make_encoder("dinov2-vits14-int8").encode(renders)
    fp32 = make_encoder("dinov2-vits14").encode(renders)
    assert not np.array_equal(int8, fp32)
    cos = (int8 * fp32).sum(1) / np.linalg.norm(int8, axis=1) / np.linalg.norm(fp32, axis=1)
    assert cos.min() > 0.99, cos
    # The renders stay told apart: each int8 key is nearest to its own fp32 key after centring.
    a, b = int8 - int8.mean(0), fp32 - fp32.mean(0)
    sims = (a / np.linalg.norm(a, axis=1, keepdims=True)) @ (b / np.linalg.norm(b, axis=1, keepdims=True)).T
    assert np.array_equal(sims.argmax(1), np.arange(len(renders)))


def test_one_image_alone_or_among_others_gives_the_same_features(renders: np.ndarray) -> None:
    encoder = make_encoder("dinov2-vits14-int8", pooling="grid:2")
    together = encoder.encode(renders)
    for i, image in enumerate(renders):
        np.testing.assert_array_equal(encoder.encode(image)[0], together[i])


def test_int8_model_is_cached_and_remade_when_damaged(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fp32 = vit_files.dinov2_backbone_path()
    (tmp_path / fp32.name).symlink_to(fp32)  # the fp32 cut is not under test here: reuse it
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(tmp_path))
    path = quantized.dinov2_int8_path()
    assert path.parent == tmp_path and "int8" in path.name and path.is_file()
    assert path.stat().st_size < fp32.stat().st_size / 2
    stamp = path.stat().st_mtime_ns
    assert quantized.dinov2_int8_path() == path and path.stat().st_mtime_ns == stamp
    path.write_bytes(path.read_bytes()[:1000])
    assert quantized.dinov2_int8_path() == path
    assert make_encoder("dinov2-vits14-int8").dim == 384


def test_the_int8_preset_is_best_vit_with_the_int8_encoder() -> None:
    int8 = ExperimentConfig.from_preset("best-vit-int8").to_dict()
    fp32 = ExperimentConfig.from_preset("best-vit").to_dict()
    assert int8["perception"]["encoder"] == "dinov2-vits14-int8"
    int8["perception"]["encoder"] = fp32["perception"]["encoder"]
    assert {k: v for k, v in int8.items() if k != "preset"} == {k: v for k, v in fp32.items() if k != "preset"}


def test_int8_refuses_padding() -> None:
    with pytest.raises(ValueError, match="one image per call"):
        make_encoder("dinov2-vits14-int8", pad=True)
