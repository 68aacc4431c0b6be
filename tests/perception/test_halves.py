"""Tests of the per-arm keys (mirror_imitation.perception.halves)."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.pixels import PixelEncoder


def test_each_half_is_encoded_on_its_own_right_arm_first() -> None:
    image = np.full((32, 32, 3), 255, np.uint8)
    changed = image.copy()
    changed[:, 24:] = 0  # the image's right side: the right arm in a mirror view
    mirror = HalvesEncoder(PixelEncoder(4), mirrored=True)
    a, b = mirror.encode(np.stack([image, changed]))
    assert mirror.dim == 2 * 48 and a.shape == (96,)
    assert not np.array_equal(a[:48], b[:48])
    np.testing.assert_array_equal(a[48:], b[48:])
    front = HalvesEncoder(PixelEncoder(4), mirrored=False)
    c, d = front.encode(np.stack([image, changed]))
    np.testing.assert_array_equal(c[:48], d[:48])
    assert not np.array_equal(c[48:], d[48:])
    assert front.name == "halves(pixels:4)"


def test_overlap_is_checked() -> None:
    with pytest.raises(ValueError, match="overlap"):
        HalvesEncoder(PixelEncoder(4), overlap=0.5)
