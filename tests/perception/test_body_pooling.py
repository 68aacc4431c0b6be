"""Tests of the poolings that read the body: ``body`` and ``bodygrid:G`` (mirror_imitation.perception.pooling)."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation.experiment.config import ExperimentConfig, identity
from mirror_imitation.experiment.parts import build_encoder
from mirror_imitation.perception import make_encoder, resize_images
from mirror_imitation.perception.focus import fit_focus
from mirror_imitation.perception.focused import FocusedEncoder
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.pooling import (
    POOLINGS,
    check_pooling_spec,
    needs_body,
    patch_coverage,
    pool_tokens,
)
from mirror_imitation.perception.vit_onnx import OnnxEncoder

SIDE, D = 4, 3


def _tokens(n: int = 2, side: int = SIDE, d: int = D, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 1 + side * side, d)).astype(np.float32)


def _white(n: int = 1, size: int = 224) -> np.ndarray:
    return np.full((n, size, size, 3), 255, dtype=np.uint8)


@pytest.fixture(scope="module")
def body_vit() -> OnnxEncoder:
    encoder = make_encoder("random-vit", pooling="body")
    assert isinstance(encoder, OnnxEncoder)
    return encoder


def test_coverage_of_a_black_square_on_white() -> None:
    image = _white()
    image[0, 14:28, 28:42] = 0  # exactly patch (1, 2) of the 16x16 grid of 14-pixel patches
    image[0, 140:154, 0:7] = (254, 255, 255)  # half of patch (10, 0): one channel off white is body
    cov = patch_coverage(image, 16)
    assert cov.shape == (1, 16, 16) and cov.dtype == np.float32
    assert cov[0, 1, 2] == 1.0 and cov[0, 10, 0] == 0.5
    cov[0, 1, 2] = cov[0, 10, 0] = 0
    assert not cov.any()
    with pytest.raises(ValueError, match="not tiled by a 15x15 patch grid"):
        patch_coverage(image, 15)


def test_body_is_the_patch_mean_when_the_body_is_everywhere_or_nowhere() -> None:
    tokens = _tokens()
    mean = pool_tokens(tokens, "mean")
    np.testing.assert_array_equal(pool_tokens(tokens, "body", np.ones((2, SIDE, SIDE))), mean)
    empty = pool_tokens(tokens, "body", np.zeros((2, SIDE, SIDE)))  # no body: the fallback, never NaN
    assert np.isfinite(empty).all()
    np.testing.assert_array_equal(empty, mean)


def test_body_weighs_each_patch_by_its_share_and_nothing_outside() -> None:
    tokens = _tokens()
    cov = np.zeros((2, SIDE, SIDE), dtype=np.float32)
    cov[:, 0, 1], cov[:, 2, 3] = 1.0, 0.5
    patches = tokens[:, 1:].reshape(2, SIDE, SIDE, D)
    want = (patches[:, 0, 1] + 0.5 * patches[:, 2, 3]) / 1.5
    np.testing.assert_allclose(pool_tokens(tokens, "body", cov), want, rtol=1e-6)
    elsewhere = tokens.copy()
    elsewhere[:, 1:][:, cov.reshape(2, -1)[0] == 0] += 100.0  # tokens of body-free patches weigh 0
    np.testing.assert_allclose(pool_tokens(elsewhere, "body", cov), want, rtol=1e-6)


def test_bodygrid_pools_the_body_box() -> None:
    tokens = _tokens()
    patches = tokens[:, 1:].reshape(2, SIDE, SIDE, D)
    cov = np.zeros((2, SIDE, SIDE), dtype=np.float32)
    cov[0, 1, 1] = cov[0, 2, 2] = 0.1  # box rows 1-2, columns 1-2 (plain mean inside, not weighted)
    cov[1, 3, 0] = 1.0  # one patch
    out = pool_tokens(tokens, "bodygrid:2", cov)
    assert out.shape == (2, 2 * 2 * D)
    np.testing.assert_array_equal(out[0].reshape(4, D), patches[0, 1:3, 1:3].reshape(4, D))
    np.testing.assert_array_equal(out[1].reshape(4, D), np.repeat(patches[1, 3, 0][None], 4, axis=0))
    assert pool_tokens(tokens, "bodygrid:4", cov).shape == (2, 16 * D)  # a box smaller than G repeats patches
    np.testing.assert_array_equal(
        pool_tokens(tokens, "bodygrid:2", np.zeros_like(cov)), pool_tokens(tokens, "grid:2")
    )  # no body: the whole grid
    np.testing.assert_array_equal(pool_tokens(tokens, "bodygrid:3", np.ones_like(cov)), pool_tokens(tokens, "grid:3"))


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            "bodygrid:0",
            r"bodygrid pooling needs a positive grid size: bodygrid:G \(e\.g\. bodygrid:2\), got bodygrid:0",
        ),
        ("bodygrid:x", r"bodygrid:G .*got bodygrid:x"),
        ("bodygrid", r"bodygrid:G .*got bodygrid:None"),
        ("body:3", r"pooling 'body' takes no ':arg' \(got body:3\); use plain 'body'"),
    ],
)
def test_bad_body_pooling_specs_say_what_to_give(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        check_pooling_spec(spec)


def test_body_poolings_need_the_coverage_and_a_grid_that_fits() -> None:
    tokens = _tokens()
    assert needs_body("body") and needs_body("bodygrid:2") and not needs_body("grid:2") and not needs_body("cls")
    assert {"body", "bodygrid"} <= set(POOLINGS.names())
    with pytest.raises(ValueError, match="reads the body: pass coverage"):
        pool_tokens(tokens, "body")
    with pytest.raises(ValueError, match=r"shape \(2, 4, 4\)"):
        pool_tokens(tokens, "body", np.ones((2, 3, 3)))
    with pytest.raises(ValueError, match=r"bodygrid:5 asks for more cells than the model's 4x4 patch grid"):
        pool_tokens(tokens, "bodygrid:5", np.ones((2, SIDE, SIDE)))


def test_the_encoder_reads_the_body_from_the_pixels_it_runs(body_vit: OnnxEncoder) -> None:
    assert body_vit.name == "random-vit[body,seed=0]" and body_vit.dim == 384
    small = np.full((2, 64, 64, 3), 255, dtype=np.uint8)
    small[0, 10:30, 20:40] = (30, 60, 90)
    small[1, 40:, :20] = (200, 10, 10)
    feats = body_vit.encode(small)  # 64x64 is resized to 224x224; the body is found there
    resized = resize_images(small, (224, 224))
    want = pool_tokens(body_vit.tokens(small), "body", patch_coverage(resized, 16))
    np.testing.assert_array_equal(feats, want.astype(np.float32))
    mean = make_encoder("random-vit", pooling="mean")
    np.testing.assert_array_equal(body_vit.encode(_white()), mean.encode(_white()))  # no body: the mean
    assert not np.allclose(feats, mean.encode(small), rtol=1e-3)
    grid = make_encoder("random-vit", pooling="bodygrid:4")
    assert grid.dim == 16 * 384 and grid.encode(small).shape == (2, 16 * 384)
    with pytest.raises(ValueError, match="bodygrid:17 asks for more cells than the model's 16x16 patch grid"):
        make_encoder("random-vit", pooling="bodygrid:17")


def test_names_and_cache_keys_tell_the_poolings_apart() -> None:
    configs = {
        p: ExperimentConfig.from_preset("imitate", encoder="dinov2-vits14", pooling=p)
        for p in ("grid:4", "mean", "body", "bodygrid:2", "bodygrid:4")
    }
    for name in ("stream_key", "twin_key"):
        keys = {getattr(identity, name)(c) for c in configs.values()}
        assert len(keys) == len(configs), name
    assert len({c.config_hash() for c in configs.values()}) == len(configs)
    assert make_encoder("random-vit", pooling="bodygrid:2").name == "random-vit[bodygrid:2,seed=0]"


def test_per_arm_keys_find_the_body_in_each_half(body_vit: OnnxEncoder) -> None:
    config = ExperimentConfig.from_preset("imitate", encoder="random-vit", pooling="body")
    built = build_encoder(config)
    assert isinstance(built, HalvesEncoder) and built.dim == 2 * 384 and "[body," in built.name
    halves = HalvesEncoder(body_vit, mirrored=True)
    frames = _white(6, 64)
    for i, frame in enumerate(frames):
        frame[30:40, 6 + 4 * i : 16 + 4 * i] = 0  # an "arm" that moves on the image's left
        frame[20:50, 30:34] = 50  # the still torso (the motion focus drops it)
    focused = FocusedEncoder(halves, fit_focus("motion:warmup=6,open=1", frames))
    keys, keep = focused.encode_kept(frames[:2])
    assert keys.shape == (2, 768) and np.isfinite(keys).all() and (keep > 0).all()
    out = focused.focus.apply(frames[:2])
    right_arm, left_arm = halves.halves(out.images, out.split)
    for half, feats in ((right_arm, keys[:, :384]), (left_arm, keys[:, 384:])):
        cov = patch_coverage(resize_images(half, (224, 224)), 16)
        np.testing.assert_array_equal(feats, pool_tokens(body_vit.tokens(half), "body", cov).astype(np.float32))
    # a mirror view: the right arm's half is the image's right side, where no body moves: the plain mean
    assert not np.allclose(keys[:, 384:], keys[:, :384], rtol=1e-3)
    np.testing.assert_array_equal(keys[:, :384], np.repeat(body_vit.encode(_white())[0][None], 2, axis=0))


def test_dinov2_body_keys_on_small_images() -> None:
    images = np.full((2, 64, 64, 3), 255, dtype=np.uint8)
    images[0, 8:56, 24:40] = (40, 40, 40)
    images[1, 20:44, 8:56] = (40, 40, 40)
    body = make_encoder("dinov2-vits14", pooling="body")
    assert body.name == "dinov2-vits14[body]" and body.dim == 384
    feats = body.encode(images)
    assert feats.shape == (2, 384) and np.isfinite(feats).all()
    assert not np.allclose(feats[0], feats[1], rtol=1e-3)
    assert not np.allclose(feats, make_encoder("dinov2-vits14", pooling="mean").encode(images), rtol=1e-3)
    boxed = make_encoder("dinov2-vits14", pooling="bodygrid:2").encode(images)
    assert boxed.shape == (2, 4 * 384) and np.isfinite(boxed).all()
