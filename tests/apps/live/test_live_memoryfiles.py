"""The files ``live --memory`` reads beside a saved memory: a damaged or crafted one is refused from its
headers, before an array is allocated and before ``--out`` is made."""

from __future__ import annotations

import io
import logging
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.live.why import THUMBNAIL_PX, load_thumbnails, save_thumbnails


def _header_only(shape: tuple[int, ...], descr: str = "|u1") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


@pytest.mark.parametrize("damage", ["truncated", "petabytes", "other size"])
def test_damaged_thumbnails_are_one_warning_and_none_shown(
    damage: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Before: ``BadZipFile`` or "Unable to allocate 26.6 PiB", after ``--out`` was made."""
    path = tmp_path / "thumbnails.npz"
    save_thumbnails(path, [np.zeros((THUMBNAIL_PX, THUMBNAIL_PX, 3), np.uint8)] * 3)
    assert len(load_thumbnails(path, 3)) == 3
    if damage == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "petabytes":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("thumbnails.npy", _header_only((3, 10**8, 10**8, 3)))
    else:
        save_thumbnails(path, [np.zeros((8, 8, 3), np.uint8)] * 3)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert load_thumbnails(path, 3) == []
    assert "thumbnails.npz is not the thumbnails of this memory" in caplog.text
