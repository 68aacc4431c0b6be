"""Tests of a focus's warm-up pool (``pool=P``): the warm-up's frames chosen farthest apart from P candidates."""

from __future__ import annotations

import numpy as np

from mirror_imitation.perception.fitted import farthest_frames
from mirror_imitation.perception.focus import canonical_focus, fit_focus, parse_focus


def _arm_scene(rest_share: float, n: int = 40, size: int = 32) -> np.ndarray:
    """White frames with a dark bar 'arm': at rest (column 4) in ``rest_share`` of them, elsewhere in the others."""
    images = np.full((n, size, size, 3), 255, np.uint8)
    rest = int(round(rest_share * n))
    for i in range(n):
        x = 4 if i < rest else 8 + (i * 3) % 20
        images[i, 8:24, x : x + 3] = 30
    return images


def test_pool_is_left_out_of_the_name_at_its_default_so_earlier_names_hold() -> None:
    assert canonical_focus("align") == "align:crop=0,max_shift=40,min_peak=0.3,open=3,threshold=25,warmup=20"
    assert canonical_focus("motion:pool=0") == canonical_focus("motion")
    assert canonical_focus("motion:pool=100") == "motion:crop=0,open=3,pool=100,threshold=25,warmup=20"
    assert parse_focus("align:pool=60").candidates == 60
    assert parse_focus("align:pool=10").candidates == 20  # never fewer than the warm-up itself
    assert parse_focus("motion").candidates == 20


def test_farthest_frames_spread_over_the_stream_and_skip_repeats() -> None:
    images = _arm_scene(0.6)
    chosen = farthest_frames(images, 8)
    assert len(set(chosen.tolist())) == 8
    assert (chosen < 24).sum() == 1  # of the 24 frames at rest, one is kept
    assert farthest_frames(images, 100).tolist() == list(range(40))
    assert (farthest_frames(images, 8) == chosen).all()  # deterministic


def test_a_pool_keeps_a_posture_the_stream_repeats_out_of_the_background() -> None:
    images = _arm_scene(0.6)  # the arm rests at column 4 in most frames: a median takes it for background
    plain = fit_focus("motion:warmup=40,open=1", images)
    pooled = fit_focus("motion:warmup=8,pool=40,open=1", images)
    at_rest = images[:1]
    assert not plain.apply(at_rest).masks[0, 8:24, 4:7].any()  # the resting arm vanished from its own key
    assert pooled.apply(at_rest).masks[0, 8:24, 4:7].all()  # with the pool it stays


def test_without_a_pool_a_longer_batch_is_fitted_whole_as_before() -> None:
    images = _arm_scene(0.2)
    a = fit_focus("motion:warmup=8,open=1", images)
    assert np.array_equal(a.background, np.median(images, axis=0).astype(np.float32))
