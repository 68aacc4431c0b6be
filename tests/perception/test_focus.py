"""Tests of the foci (mirror_imitation.perception.focus) and the encoder behind them (perception.focused)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from mirror_imitation.perception.focus import (
    FOCI,
    best_shift,
    body_column,
    canonical_focus,
    fit_focus,
    parse_focus,
    reference_of,
)
from mirror_imitation.perception.focused import FocusedEncoder, encode_kept, flipped_encoder
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.pixels import PixelEncoder


def _scene(n: int = 12, size: int = 48, seed: int = 0, dx: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A textured background with a dark square 'arm' that moves on each side of column 24 + dx."""
    rng = np.random.default_rng(seed)
    back = rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8)
    images, masks = [], []
    for i in range(n):
        image, mask = back.copy(), np.zeros((size, size), bool)
        for side in (-1, 1):
            x = 24 + dx + side * (4 + (i * 5 + (side > 0) * 3) % 14)
            y = 8 + (i * 7) % 30
            mask[y : y + 6, x - 3 : x + 3] = True
        image[mask] = (20, 20, 200)
        images.append(image)
        masks.append(mask)
    return np.stack(images), np.stack(masks)


def test_specs_are_checked_and_canonical() -> None:
    assert canonical_focus("none") == "none"
    assert canonical_focus("motion") == "motion:crop=0,open=3,threshold=25,warmup=20"
    assert canonical_focus("motion: threshold=30 ,warmup=5") == "motion:crop=0,open=3,threshold=30,warmup=5"
    assert parse_focus("saliency:threshold=0.3").get("threshold") == 0.3
    assert parse_focus("motion").warmup == 20 and parse_focus("saliency").warmup == 0
    assert set(FOCI.names()) >= {"none", "motion", "align", "saliency", "oracle"}
    for bad, says in [
        ("blur", "known: align, motion, none, oracle, saliency"),
        ("motion:size=3", "parameters: warmup=, threshold=, open=, crop="),
        ("motion:threshold=0", r"threshold must be a whole number in \[1, 254\]"),
        ("motion:threshold=2.5", "threshold must be a whole number"),
        ("motion:warmup=1", r"warmup must be a whole number in \[2, 500\]"),
        ("saliency:threshold=1.5", r"in \[0.01, 0.99\]"),
        ("none:warmup=3", "takes no ':arg'"),
        ("", "focus must be a name"),
    ]:
        with pytest.raises(ValueError, match=says):
            parse_focus(bad)


def test_none_leaves_every_image_as_it_is() -> None:
    images, _ = _scene()
    out = fit_focus("none").apply(images)
    assert out.images is images or np.array_equal(out.images, images)
    np.testing.assert_array_equal(out.keep, 1.0)


def test_motion_keeps_what_moves_on_white_and_is_deterministic() -> None:
    images, truth = _scene()
    focus = fit_focus("motion:warmup=12,open=1", images)
    out = focus.apply(images)
    kept = np.any(out.images != 255, axis=-1)
    iou = (kept & truth).sum() / (kept | truth).sum()
    assert iou > 0.9, iou
    np.testing.assert_array_equal(out.keep, kept.reshape(len(kept), -1).mean(axis=1))
    again = fit_focus("motion:warmup=12,open=1", images).apply(images)
    np.testing.assert_array_equal(again.images, out.images)
    assert abs(out.split[0] - 24.5) <= 2.0  # the arms move about column 24
    one = focus.apply(images[3])
    np.testing.assert_array_equal(one.images[0], out.images[3])  # a frame alone = in its batch


def test_a_warmup_where_nothing_moves_falls_back_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    images, _ = _scene()
    still = np.repeat(images[:1], 6, axis=0)
    with caplog.at_level(logging.WARNING):
        focus = fit_focus("motion", still)
    assert "nothing moved" in caplog.text and focus.identity
    out = focus.apply(images)
    np.testing.assert_array_equal(out.images, images)
    np.testing.assert_array_equal(out.keep, 1.0)
    assert np.isfinite(PixelEncoder(8).encode(out.images)).all()


def test_motion_needs_a_warmup() -> None:
    with pytest.raises(ValueError, match="warm-up of at least 2"):
        fit_focus("motion", None)


def test_the_flipped_focus_is_the_focus_of_the_flipped_stream() -> None:
    images, _ = _scene()
    focus = fit_focus("motion:warmup=12", images)
    flipped = np.ascontiguousarray(images[:, :, ::-1])
    a = focus.flipped().apply(flipped)
    b = focus.apply(images)
    np.testing.assert_array_equal(a.images, b.images[:, :, ::-1])
    np.testing.assert_allclose(a.split, 48 - b.split)


def _body_scene(dy: int = 0, dx: int = 0, textured: bool = False, n: int = 12) -> np.ndarray:
    """A still 'torso and head' (grey blocks) with two moving 'arms' on a white field (or a random texture),
    all moved by (dy, dx): a stream the way ``align`` sees one."""
    size = 64
    rng = np.random.default_rng(1)
    field = (
        rng.integers(0, 256, (size, size, 3), dtype=np.uint8) if textured else np.full((size, size, 3), 255, np.uint8)
    )
    images = []
    for i in range(n):
        image = field.copy()
        image[20 + dy : 44 + dy, 26 + dx : 38 + dx] = 90  # torso
        image[10 + dy : 19 + dy, 28 + dx : 36 + dx] = 140  # head
        for side in (-1, 1):
            x = 32 + dx + side * (10 + (i * 5 + (side > 0) * 3) % 12)
            y = 16 + dy + (i * 7) % 24
            image[y : y + 6, x - 2 : x + 2] = (20, 20, 200)
        images.append(image)
    return np.stack(images)


@pytest.mark.parametrize("textured", [False, True])
def test_align_finds_a_fixed_shift_by_the_still_body_even_before_a_photo(textured: bool) -> None:
    reference = fit_focus("align:warmup=12,open=1", _body_scene())
    moved = _body_scene(dy=-3, dx=5, textured=textured)
    aligned = fit_focus("align:warmup=12,open=1", moved, reference=reference_of(reference))
    assert aligned.shift == (3, -5) and not aligned.unaligned and aligned.peak > 0.8
    assert aligned.alignment() == {"dy": 3, "dx": -5, "peak": round(aligned.peak, 6), "unaligned": 0}
    if not textured:
        out, ref_out = aligned.apply(moved), reference.apply(_body_scene())
        kept, ref_kept = (np.any(o.images != 255, -1) for o in (out, ref_out))
        assert (kept & ref_kept).sum() / (kept | ref_kept).sum() > 0.9
    assert fit_focus("align:warmup=12,open=1", _body_scene(), reference=reference_of(reference)).shift == (0, 0)


def test_align_falls_back_with_a_warning_when_the_still_bodies_do_not_match(caplog) -> None:
    reference = fit_focus("align:warmup=12,open=1", _body_scene())
    noise = np.random.default_rng(2).integers(0, 256, (12, 64, 64, 3), dtype=np.uint8)
    with caplog.at_level("WARNING", logger="mirror_imitation"):
        fitted = fit_focus("align:warmup=12,open=1", noise, reference=reference_of(reference))
    assert fitted.shift == (0, 0) and fitted.unaligned and fitted.peak < 0.3
    assert "only weakly" in caplog.text and fitted.alignment()["unaligned"] == 1
    far = fit_focus("align:warmup=12,open=1,max_shift=2", _body_scene(dx=6), reference=reference_of(reference))
    assert far.shift == (0, 0) and far.unaligned, "a shift beyond max_shift is not trusted"


def test_best_shift_is_the_plain_correlation_peak() -> None:
    occupancy = np.zeros((32, 32))
    occupancy[10:14, 8:20] = 1
    assert best_shift(occupancy, occupancy, 10) == (0, 0)
    assert best_shift(occupancy, np.roll(occupancy, (2, -3), axis=(0, 1)), 10) == (2, -3)


def test_crop_cuts_to_the_mask_box_and_the_split_follows() -> None:
    images, _ = _scene()
    out = fit_focus("motion:warmup=12,crop=1", images).apply(images)
    assert out.images.shape == images.shape
    assert np.all((out.split > 0) & (out.split < 48))
    plain = fit_focus("motion:warmup=12", images).apply(images)
    assert not np.array_equal(out.images, plain.images)


def test_oracle_uses_the_renderer_masks() -> None:
    images, truth = _scene()
    focus = fit_focus("oracle", images, truth)
    out = focus.apply(images, truth)
    np.testing.assert_array_equal(np.any(out.images != 255, -1) | ~truth, True)
    np.testing.assert_allclose(out.keep, truth.reshape(len(truth), -1).mean(1))
    with pytest.raises(ValueError, match="needs the renderer's masks"):
        focus.apply(images)


def test_body_column_is_the_occupancy_symmetry_centre() -> None:
    occ = np.zeros((10, 40))
    occ[:, 10:14] = 1.0
    occ[:, 26:30] = 0.8
    assert body_column(occ) == 20.0
    assert body_column(np.zeros((4, 30))) == 15.0


def test_per_arm_keys_cut_at_the_focus_column() -> None:
    images, _ = _scene()
    focus = fit_focus("motion:warmup=12", images)
    halves = HalvesEncoder(PixelEncoder(4), mirrored=True)
    encoder = FocusedEncoder(halves, focus)
    keys, keep = encode_kept(encoder, images)
    out = focus.apply(images)
    np.testing.assert_array_equal(keys, halves.encode(out.images, out.split))
    assert keep is not None and keys.shape == (len(images), encoder.dim)
    assert encoder.name == f"halves(pixels:4)|focus={focus.spec.canonical}"
    assert isinstance(flipped_encoder(encoder), FocusedEncoder) and flipped_encoder(halves) is halves
    plain, none = encode_kept(halves, images)
    assert none is None and np.array_equal(plain, halves.encode(images))
    np.testing.assert_array_equal(halves.encode(images, np.full(len(images), 24.0)), plain)


@pytest.mark.e2e
def test_motion_on_real_renders_finds_the_arms_before_a_photo() -> None:
    from mirror_imitation.core.joints import REST_POSTURE
    from mirror_imitation.sim import make_body
    from mirror_imitation.sim.appearance import Appearance
    from mirror_imitation.sim.camera import Camera
    from mirror_imitation.sim.scene import look, parse_scene

    rng = np.random.default_rng(0)
    postures = REST_POSTURE + rng.uniform(-40, 40, size=(10, 10)) * (np.arange(10) % 5 < 4)
    images = {}
    for spec in ("clean", "clean:background=brick"):
        appearance, scene = look(parse_scene(spec), Appearance())
        body = make_body("pybullet-icub", appearance, Camera(size=96), scene)
        try:
            images[spec] = np.stack([(body.set_posture(p), body.render())[1] for p in postures])
        finally:
            body.close()
    outs = {s: fit_focus("motion:warmup=10", im).apply(im) for s, im in images.items()}
    assert 0.01 < outs["clean"].keep.mean() < 0.3
    brick, clean = (np.any(outs[s].images != 255, -1) for s in ("clean:background=brick", "clean"))
    assert (brick & clean).sum() / (brick | clean).sum() > 0.6  # the photo is gone, the arms stay
    assert abs(outs["clean"].split[0] - 48) < 6


def test_a_config_refuses_a_warmup_longer_than_a_stream() -> None:
    from mirror_imitation.experiment.config import ExperimentConfig

    with pytest.raises(ValueError, match="longer than the phase-1 stream"):
        ExperimentConfig.from_preset("imitate", focus="motion:warmup=300", max_frames=250)
    with pytest.raises(ValueError, match="longer than the twin's warm-up stream"):
        ExperimentConfig.from_preset("imitate", focus="motion:warmup=30", dataset_n=24)
    assert ExperimentConfig.from_preset("imitate", focus="motion").perception.focus.startswith("motion:crop=0")
