"""Tests of the live focus (mirror_imitation.perception.running): a ring-buffer median refitted as frames come."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation.perception.focus import fit_focus
from mirror_imitation.perception.pixels import PixelEncoder
from mirror_imitation.perception.running import RunningEncoder, RunningFocus


def _frames(n: int = 20, size: int = 32) -> np.ndarray:
    rng = np.random.default_rng(1)
    back = rng.integers(0, 256, size=(size, size, 3), dtype=np.uint8)
    frames = np.repeat(back[None], n, axis=0)
    for i in range(n):
        x = 4 + (i * 3) % 22
        frames[i, 10:16, x : x + 5] = (250, 10, 10)
    return frames


def test_frames_pass_unfocused_until_the_buffer_is_fitted_then_the_background_goes() -> None:
    frames = _frames()
    focus = RunningFocus("motion:warmup=10,open=1", every=5)
    first = focus.apply(frames[0])
    np.testing.assert_array_equal(first.images[0], frames[0])
    outs = [focus.apply(f) for f in frames[1:]]
    assert focus.seen == 20 and len(focus.buffer) == 10 and not focus.fitted.identity
    last = outs[-1].images[0]
    kept = np.any(last != 255, axis=-1)
    assert 0 < kept.mean() < 0.1  # the moving square, not the textured background
    batch = fit_focus("motion:warmup=10,open=1", frames[10:20]).apply(frames[19:20]).images[0]
    np.testing.assert_array_equal(last, batch)  # the last refit is the batch focus of the buffer


def test_a_still_camera_is_never_emptied_and_the_running_encoder_is_named() -> None:
    still = np.repeat(_frames()[:1], 12, axis=0)
    encoder = RunningEncoder(PixelEncoder(4), RunningFocus("motion:warmup=6", every=2))
    keys = encoder.encode(still)
    assert np.isfinite(keys).all() and keys.shape == (12, encoder.dim)
    np.testing.assert_array_equal(keys[-1], PixelEncoder(4).encode(still[:1])[0])
    assert encoder.name == "pixels:4|focus=motion:crop=0,open=3,threshold=25,warmup=6"


def test_the_oracle_and_bad_periods_are_refused() -> None:
    with pytest.raises(ValueError, match="renderer's masks"):
        RunningFocus("oracle")
    with pytest.raises(ValueError, match="every N >= 1"):
        RunningFocus("motion", every=0)


def test_a_body_that_holds_still_is_not_absorbed_into_the_background() -> None:
    """A square moves for 10 frames, then holds still for 30: it stays in the focus (a plain ring-buffer median
    absorbed it after half a buffer, and the focused frame then held nothing)."""
    moving = _frames(10)
    still = np.repeat(moving[-1:], 30, axis=0)
    focus = RunningFocus("motion:warmup=10,open=1", every=5)
    outs = [focus.apply(f) for f in np.concatenate([moving, still])]
    square = np.any(moving[-1] != moving[0], axis=-1) & np.all(moving[-1] == (250, 10, 10), axis=-1)
    kept = np.any(outs[-1].images[0] != 255, axis=-1)
    assert square.sum() > 0 and (kept & square).sum() == square.sum(), "the still square is kept"
    assert kept.mean() < 0.1, "the background is still left out"
