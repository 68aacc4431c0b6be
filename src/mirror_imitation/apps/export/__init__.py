"""``mirror-imitation export RUN_DIR --lerobot OUT``: a finished run as LeRobot v3.0 datasets.

The run folder stays small (postures, goals, answers: a few kB); the export
renders every frame again from them and the run's config
(:mod:`~mirror_imitation.apps.export.rerender`), after checking that a
re-rendered frame still gives the key and the answer the run computed. It
writes two datasets, ``OUT/mirror`` (phase 1) and ``OUT/twin`` (phase 2)
(:mod:`~mirror_imitation.apps.export.datasets`), in the layout of
:mod:`~mirror_imitation.apps.export.lerobot`, plus ``OUT/export.json`` (what was
exported from where, and what was checked).

Everything is checked before anything is written: ``OUT`` must be absent or
an empty folder, the run whole and unchanged (:mod:`~mirror_imitation.apps.export.runread`),
its scene renderable (an image-file backdrop deleted since is named), PyAV
installed. The datasets are written into a temporary folder beside ``OUT``
and renamed onto it when whole; a failure leaves nothing behind, and the
temporary folders of an export to the same ``OUT`` that was killed
(``kill -9``: no cleanup ran) are removed by the next one (an export still
writing holds a lock on its folder, which is left alone).
"""

from __future__ import annotations

import fcntl
import glob
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mirror_imitation import __version__, fileio
from mirror_imitation.apps.export.datasets import ROBOT_TYPE, mirror_dataset, twin_dataset
from mirror_imitation.apps.export.lerobot import CODEBASE_VERSION, write_dataset
from mirror_imitation.apps.export.rerender import check_frames, check_scene_files, learner_body, opened, twin_body
from mirror_imitation.apps.export.runread import RunRecord, read_run
from mirror_imitation.apps.export.video import check_av
from mirror_imitation.sim.camera import Camera

DEFAULT_FPS = 10
"""Frames per second of the datasets: phase 1 has no clock of its own (one frame per step of ``step_deg``)."""
MANIFEST_FILE = "export.json"
TMP_LOCK = ".export.lock"
"""The lock file an export holds in its temporary folder while it writes (removed before the rename)."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExportReport:
    """What an export wrote: the folder, each dataset's episodes and frames, and what was checked."""

    out: Path
    datasets: dict[str, dict[str, int]]
    checked: list[str]

    def line(self) -> str:
        """The line ``export`` prints."""
        parts = [f"{name}: {d['episodes']} episode(s), {d['frames']} frames" for name, d in self.datasets.items()]
        return f"LeRobot {CODEBASE_VERSION} datasets in {self.out} ({'; '.join(parts)})"


def check_out(out: str | Path) -> Path:
    """``out`` as a new export folder: absent or an empty folder, in a folder this user can write."""
    path = Path(out)
    if str(out).strip() == "":
        raise ValueError("--lerobot is empty; name a new folder for the datasets")
    try:
        str(path.resolve()).encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(
            f"--lerobot {str(path)!r} is not a UTF-8 path (a dataset's files name their folder in UTF-8); "
            "choose a name of UTF-8 characters"
        ) from None
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path} is a file; --lerobot names a new folder for the datasets")
    if path.is_dir() and any(path.iterdir()):
        raise FileExistsError(f"{path} exists and is not empty; an export never overwrites: choose another --lerobot")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise FileNotFoundError(f"the folder {parent} of --lerobot {path} does not exist; create it first")
    if not fileio.writable(parent):
        raise PermissionError(f"cannot write into {parent} (read-only or not yours); choose another --lerobot")
    return path


def export_lerobot(run_dir: str | Path, out: str | Path, *, fps: int = DEFAULT_FPS) -> ExportReport:
    """Export the finished run in ``run_dir`` as LeRobot v3.0 datasets into the new folder ``out``."""
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 240:
        raise ValueError(f"--fps must be a whole number of frames per second in [1, 240], got {fps!r}")
    check_av()
    dest = check_out(out)
    record = read_run(run_dir)
    check_scene_files(record.config)
    checked = check_frames(record)
    _remove_killed(dest)
    tmp = Path(tempfile.mkdtemp(dir=dest.resolve().parent, prefix=_tmp_prefix(dest)))
    try:
        with open(tmp / TMP_LOCK, "a+") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            counts = _write(record, tmp, fps)
            manifest = _manifest(record, fps, counts, checked)
            fileio.write_json(tmp / MANIFEST_FILE, manifest)
            os.chmod(tmp, 0o777 & ~_umask())
            (tmp / TMP_LOCK).unlink()
            os.replace(tmp, dest)
    except OSError as err:  # a full disk, say: named by the file of OUT, not of the temporary folder
        raise _named_in(err, tmp, dest) from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return ExportReport(dest, counts, checked)


def _named_in(err: OSError, tmp: Path, dest: Path) -> OSError:
    """``err`` about a file in ``tmp`` (or about none) as the same error about its place in ``dest``."""
    if err.errno is None:
        return err
    name = Path(err.filename) if err.filename else None
    if name is not None and not name.resolve().is_relative_to(tmp.resolve()):
        return err
    inside = dest if name is None else dest / name.resolve().relative_to(tmp.resolve())
    return type(err)(err.errno, err.strerror, str(inside))


def _tmp_prefix(dest: Path) -> str:
    return f".{dest.name}.tmp."


def _remove_killed(dest: Path) -> int:
    """Remove the temporary folders beside ``dest`` that a killed export to it left; how many.

    A folder whose lock can be taken has no writer any more; one whose lock is held is being written.
    """
    removed = 0
    for tmp in dest.resolve().parent.glob(glob.escape(_tmp_prefix(dest)) + "*"):
        if tmp.is_symlink() or not tmp.is_dir():
            continue
        try:
            with open(tmp / TMP_LOCK, "a+") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # another export writes it now (or it is not ours to open)
        shutil.rmtree(tmp, ignore_errors=True)
        removed += not tmp.exists()
    if removed:
        log.info("removed %d temporary folder(s) of a killed export beside %s", removed, dest)
    return removed


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write(record: RunRecord, root: Path, fps: int) -> dict[str, dict[str, int]]:
    size = Camera().size
    counts = {}
    with opened(learner_body(record.config)) as learner:
        features, episodes = mirror_dataset(record, learner, size)
        info = write_dataset(root / "mirror", fps=fps, features=features, episodes=episodes, robot_type=ROBOT_TYPE)
        counts["mirror"] = {"episodes": info["total_episodes"], "frames": info["total_frames"]}
    with opened(twin_body(record.config)) as twin:
        features, episodes = twin_dataset(record, twin, size)
        info = write_dataset(root / "twin", fps=fps, features=features, episodes=episodes, robot_type=ROBOT_TYPE)
        counts["twin"] = {"episodes": info["total_episodes"], "frames": info["total_frames"]}
    return counts


def _manifest(record: RunRecord, fps: int, counts: dict[str, dict[str, int]], checked: list[str]) -> dict[str, Any]:
    return {
        "run": str(record.folder.resolve()),
        "config_hash": record.config.config_hash(),
        "codebase_version": CODEBASE_VERSION,
        "fps": fps,
        "datasets": counts,
        "checked": checked,
        "exported_by": f"mirror-imitation {__version__}",
        "provenance": record.metrics.get("provenance"),
    }
