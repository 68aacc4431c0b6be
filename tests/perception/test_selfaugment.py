"""Augmentation the robot can do by itself: its body stays its body, only the background is replaced, by seed."""

import numpy as np
import pytest

from mirror_imitation.perception.selfaugment import (
    AugmentSpec,
    augment,
    canonical_augment,
    morph_masks,
    parse_augment,
    texture,
)


def _batch(n: int = 6, side: int = 24) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    masks = np.zeros((n, side, side), dtype=bool)
    masks[:, 6:18, 8:14] = True
    images = np.full((n, side, side, 3), 255, np.uint8)
    images[masks] = rng.integers(0, 200, size=(int(masks.sum()), 3), dtype=np.uint8)
    return images, masks


def test_a_new_background_replaces_only_what_is_outside_the_mask() -> None:
    images, masks = _batch()
    out, kept = augment(images, masks, parse_augment("bg=1"), np.random.default_rng(0))
    assert np.array_equal(kept, masks)
    assert np.array_equal(out[masks], images[masks])  # body pixels stay body, untouched
    assert (out[~masks] != 255).any(axis=-1).mean() > 0.5  # the white field became a texture


def test_moved_and_relit_images_keep_their_body_inside_the_mask_and_white_outside_without_bg() -> None:
    images, masks = _batch()
    out, kept = augment(images, masks, parse_augment("shift=3,scale=0.1,mask=1"), np.random.default_rng(0))
    assert kept.shape == masks.shape and kept.any(axis=(1, 2)).all()
    assert (out[~kept] == 255).all()  # what the mask does not hold is the white field
    lit, lit_masks = augment(images, masks, parse_augment("light=0.3,color=0.2"), np.random.default_rng(0))
    assert np.array_equal(lit_masks, masks) and not np.array_equal(lit, images)


def test_augmentation_is_deterministic_by_seed_and_off_changes_nothing() -> None:
    images, masks = _batch()
    spec = parse_augment("shift=3,scale=0.1,light=0.2,bg=0.5,mask=1")
    a = augment(images, masks, spec, np.random.default_rng(7))
    b = augment(images, masks, spec, np.random.default_rng(7))
    c = augment(images, masks, spec, np.random.default_rng(8))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and not np.array_equal(a[0], c[0])
    same, same_masks = augment(images, masks, AugmentSpec(), np.random.default_rng(0))
    assert np.array_equal(same, images) and np.array_equal(same_masks, masks) and same is not images


def test_a_mask_eroded_or_dilated_by_a_pixel() -> None:
    _, masks = _batch(1)
    grown, shrunk = morph_masks(masks, 1), morph_masks(masks, -1)
    assert grown.sum() == 14 * 8 and shrunk.sum() == 10 * 4 and (shrunk <= masks).all() and (masks <= grown).all()


@pytest.mark.parametrize("kind", ["noise", "stripes", "field", "blur"])
def test_every_texture_is_an_rgb_image(kind: str) -> None:
    out = texture(np.random.default_rng(0), 16, kind)
    assert out.shape == (16, 16, 3) and out.dtype == np.uint8


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("shift=2.5", "whole number"),
        ("bg=2", "from 0 to 1"),
        ("photo=brick", "key=value with a key"),
        ("shift", "key=value"),
        (3, "is text"),
    ],
)
def test_a_bad_spec_says_what_to_fix(spec: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_augment(spec)


def test_the_canonical_spec_sorts_every_parameter() -> None:
    assert canonical_augment("shift=3,bg=0.5") == "bg=0.5,color=0,light=0,mask=0,scale=0,shift=3"
    assert canonical_augment("none") == canonical_augment("shift=0") == "none"
