"""A full disk: the ``error:`` line names the file that could not be written (never a temporary file, never
no file), a folder the command made and left empty is removed, and ``run`` says how to finish.

The disk is a small tmpfs filled to the last byte (root, as the read-only tests do), or, where none can be
mounted, ``OSError(ENOSPC)`` raised where a file is written, as the kernel raises it: without a file name.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from mirror_imitation import fileio
from mirror_imitation.cli import main

POSTURE = "0,90,0,30,0,0,90,0,30,0"


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """An empty folder on a file system with no byte free (a 64 KiB tmpfs filled up)."""
    folder = tmp_path / "full"
    folder.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(folder)]
    if os.geteuid() != 0 or shutil.which("mount") is None or subprocess.run(mount, capture_output=True).returncode:
        pytest.skip("a full disk needs root and mount (a tmpfs)")
    try:
        with open(folder / ".filler", "wb", buffering=0) as filler:
            try:
                while True:
                    filler.write(b"\0" * 4096)
            except OSError as err:
                assert err.errno == errno.ENOSPC
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def _disk_full(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_writer_that_finds_the_disk_full_is_named_by_its_file_and_its_new_folders_go(tmp_path: Path) -> None:
    dest = tmp_path / "new" / "deeper" / "x.json"
    with pytest.raises(OSError) as raised, fileio.atomic_path(dest) as tmp:
        tmp.write_bytes(b"half")
        _disk_full()
    assert raised.value.errno == errno.ENOSPC and raised.value.filename == str(dest)
    assert list(tmp_path.iterdir()) == []  # no temporary file, no empty folder


def test_a_full_disk_names_the_image_render_could_not_write(full_disk: Path, capsys: pytest.CaptureFixture) -> None:
    """Before: ``error: cannot use: No space left on device; free some disk space``."""
    out = full_disk / "robot.png"
    assert main(["render", "--posture", POSTURE, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"error: cannot use {out}: No space left on device; free some disk space" in err, err
    assert sorted(p.name for p in full_disk.iterdir()) == [".filler"]


def test_a_full_disk_leaves_no_empty_folder_behind(full_disk: Path, capsys: pytest.CaptureFixture) -> None:
    """Before, ``dataset --out NEW/d.npz`` left ``NEW`` behind, empty."""
    out = full_disk / "new" / "d.npz"
    assert main(["dataset", "--n", "60", "--out", str(out)]) == 2
    assert f"cannot use {out}: No space left on device" in capsys.readouterr().err
    assert sorted(p.name for p in full_disk.iterdir()) == [".filler"]
