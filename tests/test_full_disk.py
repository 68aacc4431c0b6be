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
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from mirror_imitation import fileio
from mirror_imitation.cli import main

POSTURE = "0,90,0,30,0,0,90,0,30,0"


@contextmanager
def _small_disk(folder: Path, free: int) -> Iterator[Path]:
    """``folder`` (made) on a 256 KiB tmpfs with about ``free`` bytes left (0: none)."""
    folder.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(folder)]
    if os.geteuid() != 0 or shutil.which("mount") is None or subprocess.run(mount, capture_output=True).returncode:
        pytest.skip("a full disk needs root and mount (a tmpfs)")
    try:
        with open(folder / ".filler", "wb", buffering=0) as filler:
            try:
                while shutil.disk_usage(folder).free > free:
                    filler.write(b"\0" * 4096)
            except OSError as err:
                assert err.errno == errno.ENOSPC
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """An empty folder on a file system with no byte free."""
    with _small_disk(tmp_path / "full", 0) as folder:
        yield folder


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


def test_a_full_disk_leaves_no_empty_folder_behind(
    full_disk: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before, ``dataset --out NEW/d.npz`` left ``NEW`` behind, empty. (The dataset is a small one made at once:
    what is tested is its writing.)"""
    import numpy as np

    from mirror_imitation.posture import babbling

    def small(config: babbling.BabblingConfig, log: object = None) -> babbling.BabblingDataset:
        stats = {"targets_tried": 1, "targets_reached": 1, "reach_rate": 1.0, "seconds": 0.0}
        return babbling.BabblingDataset(np.zeros((5, 10)), np.zeros((1, 10)), np.zeros(5), np.zeros(1), config, stats)

    monkeypatch.setattr(babbling, "build_dataset", small)
    out = full_disk / "new" / "d.npz"
    assert main(["dataset", "--n", "60", "--out", str(out)]) == 2
    assert f"cannot use {out}: No space left on device" in capsys.readouterr().err
    assert sorted(p.name for p in full_disk.iterdir()) == [".filler"]


RUN = ["--encoder", "pixels:8", "--t", "3", "--n-test", "2", "--max-frames", "30", "--no-progress", "--no-cache"]
LIVE = ["--clock", "sim", "--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--no-showcase", "-q"]


@pytest.mark.parametrize("command", [["run", *RUN], ["live", *LIVE]])
def test_a_command_that_finds_the_disk_full_at_once_names_the_file_and_removes_its_folder(
    command: list[str], full_disk: Path, capsys: pytest.CaptureFixture
) -> None:
    """Before: no file named, and an empty ``--out`` left behind (which a retry then had to be told about)."""
    out = full_disk / "r"
    assert main([*command, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"error: cannot use {out / 'config.json'}: No space left on device; free some disk space" in err, err
    assert "--resume" not in err
    assert sorted(p.name for p in full_disk.iterdir()) == [".filler"]


@pytest.mark.e2e
def test_a_run_that_fills_the_disk_after_it_started_says_how_to_finish_it(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``phase1.npz`` cannot be written (``config.json`` was): the line names it and the resume command."""
    import numpy as np

    real = np.savez_compressed

    def phase1_fills_the_disk(file: object, *args: object, **kwargs: object) -> None:
        if "phase1" in str(file):
            _disk_full()
        real(file, *args, **kwargs)

    monkeypatch.setattr(np, "savez_compressed", phase1_fills_the_disk)
    out = tmp_path / "r"
    assert main(["run", *RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"error: cannot write {out / 'phase1.npz'}: No space left on device; free some disk space, then " in err
    assert f"finish the run with: mirror-imitation run --resume {out}" in err, err
    assert (out / "config.json").is_file()


@pytest.mark.e2e
def test_a_recording_that_fills_the_disk_names_it_and_rerun_prints_nothing_of_its_own(tmp_path: Path) -> None:
    """Before: Rerun's own ANSI-coloured ERROR and WARN lines, naming ``.run.rrd.tmp.XXXX.rrd``."""
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")
    with _small_disk(tmp_path / "disk", 64 * 1024) as disk:  # room for the start of the recording only
        rrd = disk / "run.rrd"
        argv = [sys.executable, "-m", "mirror_imitation.cli", "run", *RUN, "--out", str(tmp_path / "r")]
        env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
        env["PYTHONPATH"] = str(Path(fileio.__file__).parents[1])
        done = subprocess.run([*argv, "--rerun", str(rrd)], capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        assert f"the Rerun recording {rrd} could not be written" in done.stderr, done.stderr
        assert "its disk is full" in done.stderr
        assert ".tmp." not in done.stderr and "\x1b[" not in done.stderr, done.stderr
        assert sorted(p.name for p in disk.iterdir()) == [".filler"]
