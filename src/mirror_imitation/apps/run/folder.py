"""A results folder that ``run``, ``study`` and ``live`` write into: its file names, checks, lock and resume hint.

A new run writes only into a folder that is absent or empty (results are
never overwritten) and holds an exclusive lock on it while it writes. Each
application says how one of its folders is finished after an interruption:
``run`` and ``study`` resume, ``live`` cannot (its hint says to choose
another folder instead).
"""

from __future__ import annotations

import errno
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

from mirror_imitation.fileio import writable

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.json"
MEMORY_FILE = "memory.npz"
PHASE1_FILE = "phase1.npz"
PHASE2_FILE = "phase2.npz"
LOCK_FILE = ".lock"
STUDY_FILE = "study.json"

RESUME_COMMANDS: dict[str, str | None] = {
    "run": "mirror-imitation run --resume {out}",
    "study": "mirror-imitation study --resume {out}",
    "live": None,
    "track": None,
}
"""How each application finishes one of its interrupted folders (``None``: it cannot)."""
RESUME_FILES = {"run": CONFIG_FILE, "study": STUDY_FILE}
"""The file an application's folder holds from its start, without which it cannot be resumed."""


def resume_command(app: str, out: str | Path) -> str | None:
    """The command that finishes ``app``'s interrupted folder ``out``, or ``None`` if ``app`` cannot resume."""
    if app not in RESUME_COMMANDS:
        raise ValueError(f"unknown application {app!r}; one of {', '.join(sorted(RESUME_COMMANDS))}")
    template = RESUME_COMMANDS[app]
    return None if template is None else template.format(out=out)


def new_run_dir(root: str | Path = "runs", preset: str = "paper") -> Path:
    """A fresh timestamped folder name under ``root`` (not created)."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    path = Path(root) / f"{stamp}-{preset}"
    n = 1
    while path.exists():
        n += 1
        path = Path(root) / f"{stamp}-{preset}-{n}"
    return path


def check_new_out(out: str | Path, app: str = "run") -> Path:
    """``out`` as a results folder a new ``app`` run may use: absent or an empty folder, writable.

    The error for a non-empty folder ends with ``app``'s way to finish it
    (:func:`resume_command`), or only asks for another folder if ``app`` cannot resume.
    """
    if str(out).strip() == "":
        raise ValueError("--out is empty; give a folder name (or leave --out out for a new folder)")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path} is a file, not a folder; choose another --out")
    if path.is_dir() and any(path.iterdir()):
        resume = resume_command(app, path)
        marker = RESUME_FILES.get(app)
        if resume is None:
            hint = f" ({app} runs cannot be resumed)"
        elif marker is not None and not (path / marker).is_file():
            held = sorted(p.name for p in path.iterdir())
            shown = ", ".join(held[:3]) + (f" and {len(held) - 3} more" if len(held) > 3 else "")
            hint = f" (it holds {shown} but no {marker}: it is not a {app} folder to resume)"
        else:
            hint = f" (or finish it: {resume})"
        raise FileExistsError(
            f"{path} exists and is not empty; results are never overwritten: choose another --out{hint}"
        )
    if not writable(path):
        raise PermissionError(
            f"cannot write into {path}: the folder (or its parent) is not writable; choose another --out"
        )
    return path


@contextmanager
def locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on folder ``out`` (a second run into it fails at once)."""
    import fcntl

    with open(out / LOCK_FILE, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EAGAIN, errno.EACCES):
                raise FileExistsError(
                    f"another run is writing into {out} right now; wait for it or choose another folder"
                ) from err
            raise
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
