"""The files ``live --memory`` reads beside a saved memory: a damaged or crafted one is refused from its
headers, before an array is allocated and before ``--out`` is made."""

from __future__ import annotations

import io
import json
import logging
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.live.why import THUMBNAIL_PX, load_thumbnails, save_thumbnails
from mirror_imitation.cli import main
from mirror_imitation.core.memory import AssociativeMemory

SMALL = ["--clock", "sim", "--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--no-showcase", "-q"]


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


@pytest.mark.parametrize("capacity", [700_000, 10**400], ids=["700000", "10^400"])
def test_a_memory_of_a_capacity_no_run_can_have_is_refused_from_its_metadata_before_its_arrays_are_read(
    capacity: int, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: the arrays were read (4.3 GB for a consistent 700000 x 768 file), then the error blamed --t."""
    memory = AssociativeMemory(768, 2, capacity=5, encoder="pixels:16")
    memory.add(np.ones(768, np.float32), np.zeros(2))
    path = tmp_path / "memory.npz"
    memory.save(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"][0]))
    np.savez(path, **{**arrays, "meta": np.array([json.dumps({**meta, "capacity": capacity})])})

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("the memory's arrays were read")

    monkeypatch.setattr(AssociativeMemory, "load", never)
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--memory", str(path), "--out", str(out)]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"{path} holds a memory of capacity" in errors[0], errors
    assert "'capacity' of its metadata" in errors[0] and "--t" not in errors[0]
    assert not out.exists()
