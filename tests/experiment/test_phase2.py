"""Phase 2: the twin as an image source, its keys, and the memory's answer (mirror_imitation.experiment.phase2)."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np
import pytest

from mirror_imitation.core.joints import PAPER_RANGES_DEG, as_postures
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase2 import (
    ImageSource,
    TwinSource,
    answer,
    twin_keys,
    twin_keys_kept,
    twin_sets_kept,
)
from mirror_imitation.perception import make_encoder
from mirror_imitation.perception.focus import fit_focus
from mirror_imitation.perception.focused import FocusedEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body, make_body
from mirror_imitation.sim.camera import Camera

POSTURES = np.stack([np.linspace(-20, 20, 10) + 6 * i for i in range(3)])


@pytest.fixture(scope="module")
def twin() -> Iterator[Body]:
    body = make_body(camera=Camera())
    yield body
    body.close()


def test_the_twin_is_an_image_source_that_takes_each_posture_in_turn(twin: Body) -> None:
    source = TwinSource(twin, POSTURES, masks=True)
    assert isinstance(source, ImageSource) and len(source) == 3
    images = list(source)
    assert len(images) == 3 and len(source.masks) == 3
    assert images[0].dtype == np.uint8 and images[0].ndim == 3
    assert source.masks[0].shape == images[0].shape[:2] and source.masks[0].any()
    np.testing.assert_allclose(twin.posture, as_postures(POSTURES[-1])[0], atol=1e-6)
    assert not np.array_equal(images[0], images[1])
    assert len(list(source)) == 3 and len(source.masks) == 3  # a second pass starts the masks again


def test_a_twin_out_of_view_is_warned_about_once(caplog: pytest.LogCaptureFixture) -> None:
    away = make_body(camera=Camera(offset=(0.0, 50.0, 0.0)))
    try:
        with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
            keys = twin_keys(away, POSTURES, make_encoder("pixels:8"))
    finally:
        away.close()
    assert keys.shape == (3, 8 * 8 * 3)
    assert sum("not in view" in r.getMessage() for r in caplog.records) == 1


def test_the_twin_keys_are_the_encoder_of_its_images_and_each_set_keeps_its_own(twin: Body) -> None:
    encoder = make_encoder("pixels:8")
    images = np.stack(list(TwinSource(twin, POSTURES)))
    keys = twin_keys(twin, POSTURES, encoder)
    np.testing.assert_array_equal(keys, encoder.encode(images))
    seen: list[int] = []
    both = twin_sets_kept(twin, [POSTURES, POSTURES[:1]], encoder, progress=seen.append)
    assert sum(seen) == 4
    np.testing.assert_array_equal(both[0][0], keys)
    np.testing.assert_array_equal(both[1][0], keys[:1])
    assert both[0][1] is None and both[1][1] is None  # no focus: no keep fractions


def test_behind_a_focus_the_twin_keys_carry_each_images_keep_fraction(twin: Body) -> None:
    source = TwinSource(twin, POSTURES, masks=True)
    warmup = np.stack(list(source))
    masks = np.stack(source.masks)
    encoder = FocusedEncoder(make_encoder("pixels:8"), fit_focus("oracle", warmup, masks))
    keys, keep = twin_keys_kept(twin, POSTURES, encoder, masks=True)
    assert keys.shape == (3, encoder.dim)
    assert keep is not None and keep.shape == (3,) and np.all((keep > 0) & (keep < 1))


def test_the_answer_is_the_memorys_latent_decoded_into_range(codec: PostureCodec) -> None:
    memory = AssociativeMemory(4, codec.latent_dim, rule="cosine", d=0.05, eps=0.0, capacity=10)
    rng = np.random.default_rng(0)
    stored_keys = rng.normal(size=(3, 4))
    for k in stored_keys:
        memory.add(k, rng.uniform(-1, 1, codec.latent_dim))
    keep, alignment = np.array([0.5, 0.4, 0.3]), {"dy": 1.0, "dx": 0.0, "peak": 0.9, "unaligned": 0.0}
    out = answer(stored_keys, memory, codec, keep, alignment)
    expected, _ = memory.query(stored_keys)
    np.testing.assert_array_equal(out.answers, expected)
    np.testing.assert_array_equal(out.taken, as_postures(codec.decode(expected)))
    low, high = PAPER_RANGES_DEG.T
    assert np.all(out.taken >= low) and np.all(out.taken <= high)
    assert out.keep is keep and out.alignment is alignment
