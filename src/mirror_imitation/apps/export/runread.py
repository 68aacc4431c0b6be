"""What ``export`` reads from a results folder, checked whole before anything is written.

A finished ``run`` folder holds everything an export needs:

- ``config.json``: the settings that render both phases again (the scenes, the
  body backend, the twin's look and view, ``flip``);
- ``metrics.json``: that the run finished, and its ``config_hash`` (a
  ``config.json`` edited since would render other frames: it is refused);
- ``phase1.npz``: every frame's posture, value, kept flag and babbling goal;
- ``phase2.npz``: per test set what the twin showed, the target, what the
  imitator took and the memory's answers;
- ``memory.npz``: the stored keys, against which a re-rendered frame is checked.

A ``live`` folder holds phase 1's postures, values and kept flags but neither
the goals nor what the twin showed per trial; :func:`read_run` says so. Every
problem is one ``ValueError`` or ``FileNotFoundError`` line naming the file.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.run.folder import CONFIG_FILE, MEMORY_FILE, METRICS_FILE, PHASE1_FILE, PHASE2_FILE
from mirror_imitation.core.joints import JOINT_NAMES, N_DOF, PAPER_RANGES_DEG
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.testsets import MAX_POSTURES
from mirror_imitation.npzread import check_rows, read_npz
from mirror_imitation.posture.codec import MAX_LATENT_DIM

LIVE_FILE = "live.json"
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)
MAX_SETS = 16
"""The most test sets a run's ``phase2.npz`` may name (a run has two)."""
MAX_NAME = 64
"""The longest name of a test set, in 8-byte units (a run's are a few letters)."""
RANGE_SLACK_DEG = 1e-3
"""How far outside a joint's range a saved posture may be (rounding), in degrees."""


@dataclass(frozen=True)
class ShownSet:
    """Phase 2 of one test set: the twin's ``shown`` postures, the ``target``, the imitator's ``taken``
    postures and the memory's ``answers`` (latent), and the ``raw`` postures (held-out only)."""

    key: str
    shown: np.ndarray
    target: np.ndarray
    taken: np.ndarray
    answers: np.ndarray
    raw: np.ndarray | None


@dataclass(frozen=True)
class RunRecord:
    """A finished run's folder, read and checked: its config and metrics, phase 1's frames, phase 2's sets."""

    folder: Path
    config: ExperimentConfig
    metrics: dict[str, Any]
    postures: np.ndarray
    values: np.ndarray
    kept: np.ndarray
    goals: np.ndarray
    sets: tuple[ShownSet, ...]
    main: str
    memory: AssociativeMemory


def _need(folder: Path, name: str, what: str) -> Path:
    path = folder / name
    if not path.is_file():
        raise FileNotFoundError(f"{folder} is not a finished run: {name} ({what}) is missing")
    return path


def _live_gaps(folder: Path) -> None:
    """Refuse a ``live`` folder, saying what it lacks for an export."""
    if not (folder / LIVE_FILE).is_file():
        return
    missing = []
    try:
        with np.load(folder / PHASE1_FILE, allow_pickle=False) as z:
            if "goals" not in z.files:
                missing.append(f"each frame's babbling goal (the action) in {PHASE1_FILE}")
    except (*_DAMAGED, FileNotFoundError):
        missing.append(PHASE1_FILE)
    if not (folder / PHASE2_FILE).is_file():
        missing.append(
            f"what the twin showed and the imitator took per trial ({PHASE2_FILE}; a live run keeps a timeline)"
        )
    if missing:
        raise ValueError(
            f"{folder} is a live run, which lacks what an export needs: {'; '.join(missing)}; "
            f"export a batch run instead (mirror-imitation run --config {folder / CONFIG_FILE} --out NEW)"
        )


def _config(folder: Path, metrics: dict[str, Any]) -> ExperimentConfig:
    config = ExperimentConfig.from_dict(fileio.read_json(_need(folder, CONFIG_FILE, "the run's settings")))
    saved = metrics.get("config_hash")
    if saved is not None and saved != config.config_hash():
        raise ValueError(
            f"{folder / CONFIG_FILE} was changed after the run (its hash {config.config_hash()} is not the "
            f"{saved} of {METRICS_FILE}); restore it: the frames are rendered again from it"
        )
    return config


def _phase1(folder: Path, config: ExperimentConfig) -> dict[str, np.ndarray]:
    path = _need(folder, PHASE1_FILE, "the phase-1 frames")
    try:
        most = config.phase1.max_frames
        widths = {"postures": N_DOF, "goals": N_DOF, "values": MAX_LATENT_DIM, "kept": 1}
        check_rows(path, most, "a run's phase 1 sees (its max_frames)", widths)
        arrays = read_npz(path, ("postures", "values", "kept", "goals"))
    except _DAMAGED as err:
        raise ValueError(f"{path} is damaged ({err}); it cannot be exported") from None
    if "goals" not in arrays:
        raise ValueError(
            f"{path} holds no babbling goals (made before export existed); repeat the run with "
            f"mirror-imitation run --config {folder / CONFIG_FILE} --out NEW and export that"
        )
    if len(arrays) != 4:
        raise ValueError(f"{path} is damaged: it lacks {sorted({'postures', 'values', 'kept'} - set(arrays))}")
    n = len(arrays["kept"])
    shapes_ok = (
        arrays["postures"].shape == (n, N_DOF)
        and arrays["goals"].shape == (n, N_DOF)
        and arrays["values"].ndim == 2
        and len(arrays["values"]) == n
        and n > 1
    )
    if not shapes_ok:
        raise ValueError(f"{path} is damaged: its frames' postures, values, kept flags and goals do not agree")
    _check_numbers(path, {k: arrays[k] for k in ("postures", "goals")}, {"values": arrays["values"]})
    return arrays


def _check_numbers(path: Path, postures: dict[str, np.ndarray], others: dict[str, np.ndarray]) -> None:
    """Refuse, naming ``path`` and the array, numbers that are not finite or postures out of the joints' ranges
    (an export would write them as ``inf`` into ``observation.state``)."""
    for name, a in {**postures, **others}.items():
        if a.dtype.kind not in "fiu" or not np.isfinite(a).all():
            raise ValueError(f"{path} is damaged: its {name} hold numbers that are not finite")
    lo, hi = PAPER_RANGES_DEG[:, 0] - RANGE_SLACK_DEG, PAPER_RANGES_DEG[:, 1] + RANGE_SLACK_DEG
    for name, a in postures.items():
        out = (a < lo) | (a > hi)
        if out.any():
            row, joint = (int(i[0]) for i in np.nonzero(out))
            raise ValueError(
                f"{path} is damaged: its {name} hold {a[row, joint]:.4g} deg for {JOINT_NAMES[joint]} (row {row}), "
                f"outside its range {PAPER_RANGES_DEG[joint, 0]:g}..{PAPER_RANGES_DEG[joint, 1]:g}"
            )


def _phase2(folder: Path, config: ExperimentConfig) -> tuple[tuple[ShownSet, ...], str]:
    path = _need(folder, PHASE2_FILE, "what the twin showed and the imitator took")
    try:
        most = max(config.phase2.n_test, MAX_POSTURES)
        check_rows(path, MAX_SETS, "a run's test sets are", {"sets": MAX_NAME, "main": MAX_NAME})
        sets = read_npz(path, ["sets"]).get("sets", np.zeros(0, str))
        parts = ("shown", "target", "taken", "answers", "raw")
        widths = {f"{key}.{part}": N_DOF for key in map(str, sets) for part in parts}
        check_rows(path, most, "a test set holds", widths)
        with np.load(path, allow_pickle=False) as z:
            keys = [str(k) for k in z["sets"]]
            main = str(z["main"])
            sets = tuple(
                ShownSet(
                    key,
                    *(np.array(z[f"{key}.{part}"]) for part in ("shown", "target", "taken", "answers")),
                    np.array(z[f"{key}.raw"]) if f"{key}.raw" in z.files else None,
                )
                for key in keys
            )
    except _DAMAGED as err:
        raise ValueError(f"{path} is damaged ({err}); it cannot be exported") from None
    for s in sets:
        n = len(s.shown)
        same = s.shown.shape == s.target.shape == s.taken.shape == (n, N_DOF) and len(s.answers) == n
        if not same or n == 0 or (s.raw is not None and s.raw.shape != (n, N_DOF)):
            raise ValueError(f"{path} is damaged: the arrays of test set {s.key!r} do not agree")
        postures = {f"{s.key}.{part}": getattr(s, part) for part in ("shown", "target", "taken")}
        _check_numbers(path, postures, {f"{s.key}.answers": s.answers})
    if main not in keys:
        raise ValueError(f"{path} is damaged: its main test set {main!r} is not one of {keys}")
    return sets, main


def read_run(run_dir: str | Path) -> RunRecord:
    """Read and check the finished run in ``run_dir`` (see the module docstring for what it must hold)."""
    folder = Path(run_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"no run to export: {folder} is not a folder")
    _need(folder, CONFIG_FILE, "the run's settings")
    _live_gaps(folder)
    metrics = fileio.read_json(_need(folder, METRICS_FILE, "written when the run finished"))
    if not isinstance(metrics, dict):
        raise ValueError(f"{folder / METRICS_FILE} is damaged: it is not a JSON object")
    config = _config(folder, metrics)
    frames = _phase1(folder, config)
    sets, main = _phase2(folder, config)
    try:
        memory = AssociativeMemory.load(_need(folder, MEMORY_FILE, "the stored pairs"))
    except _DAMAGED as err:
        raise ValueError(f"{folder / MEMORY_FILE} is damaged ({err}); it cannot be exported") from None
    if len(memory) != int(frames["kept"].sum()):
        raise ValueError(
            f"{folder} is inconsistent: {MEMORY_FILE} holds {len(memory)} pairs but {PHASE1_FILE} kept "
            f"{int(frames['kept'].sum())}"
        )
    return RunRecord(folder, config, metrics, **frames, sets=sets, main=main, memory=memory)
