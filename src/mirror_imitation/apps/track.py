"""``mirror-imitation track``: does the imitator follow one joint at a time, in the batch run and live?

From the rest posture each of the 8 moving joints is swept alone over its
range (:func:`~mirror_imitation.experiment.tracking.sweep`); the sweep is
written as a postures file (``sweep.json``) and the twin shows it:

- ``batch/``: a whole ``run`` with that postures file (phase 1 at the mirror,
  then the twin): the imitator takes G(A(F(image))) of each swept posture;
- ``live/``: the live session on the simulated clock, from the batch run's
  memory (so both paths read the same pairs), with the twin moving through
  the sweep, holding each posture ``hold_s`` seconds. What the imitator took
  is its posture at the end of each hold; ``answered`` is G of the memory's
  latest answer then, which for the same image must be the batch run's
  answer: the simulated cameras' focus is fitted from the same warm-ups as
  the batch run's, so the same image gives the same key.

For each swept joint the imitator's matching joint (the other arm's, with a
mirror) is regressed on the twin's: slope and Pearson r per joint and path,
in ``tracking.json`` (written atomically) and as a table.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.run.folder import LOCK_FILE, MEMORY_FILE, check_new_out, locked
from mirror_imitation.core.joints import as_postures
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.tracking import Sweep, sweep, table, tracking

log = logging.getLogger(__name__)

SWEEP_FILE = "sweep.json"
TRACKING_FILE = "tracking.json"
SET_KEY = "postures"
"""The test set of a postures file (the sweep)."""


@dataclass(frozen=True)
class TrackReport:
    """What :func:`run_tracking` measured: the folder, ``tracking.json``'s content and its table."""

    out: Path
    result: dict[str, Any]
    table: str


def check_config(config: ExperimentConfig) -> None:
    """Refuse a config the sweep cannot be shown with (before anything is written)."""
    if config.phase2.postures_file:
        raise ValueError("track shows its own sweep of postures; drop --postures")


def run_tracking(
    config: ExperimentConfig,
    out: str | Path,
    *,
    steps: int = 9,
    hold_s: float = 2.0,
    joint_speed: float = 45.0,
    live: bool = True,
    cache: bool = True,
    progress: bool = False,
) -> TrackReport:
    """Sweep every moving joint, imitate it in the batch run (and live), and write ``tracking.json`` into ``out``.

    Args:
        config: the resolved config (its postures file is set to the sweep here).
        out: a new or empty folder.
        steps: values each joint is swept over.
        hold_s, joint_speed: the live twin's hold of each posture and the bodies' joint speed.
        live: also run the live session on the simulated clock.
        cache: the batch run reads and writes the key cache.
        progress: the batch run's progress bars.
    """
    from mirror_imitation.apps.live.settings import LiveConfig

    swept = sweep(steps)
    check_config(config)
    live_config = LiveConfig(clock="sim", hold_s=hold_s, joint_speed=joint_speed, showcase=False)
    out = check_new_out(out, "track")
    with fileio.new_folder(out, ignore=(LOCK_FILE,)), locked(out):  # a folder left empty is removed
        fileio.write_json(out / SWEEP_FILE, swept.postures.tolist())
        config = config.override({"postures_file": str(out / SWEEP_FILE)})
        batch = _batch(config, out / "batch", swept, cache, progress)
        paths: dict[str, Any] = {"batch": batch}
        if live:
            paths["live"] = _live(config, live_config, out / "live", swept, out / "batch" / MEMORY_FILE, batch)
        result = {
            "steps": steps,
            "mirror": config.phase1.mirror,
            "preset": config.preset,
            "t": config.memory.t,
            "hold_s": hold_s if live else None,
            "joint_speed": joint_speed if live else None,
            "paths": paths,
        }
        fileio.write_json(out / TRACKING_FILE, result)
    return TrackReport(out, result, table({name: p["joints"] for name, p in paths.items()}))


def _batch(config: ExperimentConfig, out: Path, swept: Sweep, cache: bool, progress: bool) -> dict[str, Any]:
    """Run ``run`` into ``out`` and answer the sweep again with its memory (the run keeps no postures)."""
    from mirror_imitation.apps.run.batch import _load_phase1, run_experiment
    from mirror_imitation.experiment.pipeline import build

    result = run_experiment(config, out, progress=progress, cache=cache)
    pipe = build(config)
    saved = _load_phase1(out, config, pipe)
    if saved is None:
        raise RuntimeError(f"the batch run in {out} left no whole phase 1 to answer the sweep with")
    memory, record = saved
    reader, _ = pipe.for_phase2(memory, record)
    learner = pipe.learner()
    try:
        imitations, _ = pipe.phase2(learner, reader, cache=cache)
    finally:
        learner.close()
    taken = imitations[SET_KEY].taken
    errors = np.array(result.sets[SET_KEY].errors_percent)
    again = _errors(config, swept, taken)
    if not np.allclose(again, errors, atol=1e-3):
        raise RuntimeError("answering the sweep again gave other postures than the batch run took")
    return {"folder": str(out), "joints": tracking(swept, taken, config.phase1.mirror)}


def _errors(config: ExperimentConfig, swept: Sweep, taken: np.ndarray) -> np.ndarray:
    from mirror_imitation.core.joints import mirror_posture, nmae_per_posture

    target = mirror_posture(swept.postures) if config.phase1.mirror else swept.postures
    return np.round(nmae_per_posture(taken, target), 4)


def _live(
    config: ExperimentConfig, live: Any, out: Path, swept: Sweep, memory: Path, batch: dict[str, Any]
) -> dict[str, Any]:
    """The live session on the simulated clock from the batch run's memory, through the sweep."""
    from dataclasses import replace

    from mirror_imitation.apps.live.app import run_live
    from mirror_imitation.experiment.pipeline import load_codec

    own = str(memory.parent) if config.uses_selfmodel else None  # the self-model the batch run kept in its folder
    report = run_live(config, replace(live, memory=str(memory), self_model=own), out, announce=log.info)
    outcome = report.outcome
    if outcome.status == "interrupted":  # Ctrl-C or SIGTERM: the command's interruption (exit 130 or 143)
        raise report.interrupt or KeyboardInterrupt()
    if not outcome.complete or SET_KEY not in outcome.imitations:
        raise RuntimeError(f"the live session stopped ({outcome.status}) before the twin showed the whole sweep")
    imitation = outcome.imitations[SET_KEY]
    answered = as_postures(load_codec(config).decode(imitation.answers))
    mirror = config.phase1.mirror
    batch_answers = np.array([row["answers_deg"] for row in batch["joints"].values()])
    live_answers = np.array([row["answers_deg"] for row in tracking(swept, answered, mirror).values()])
    return {
        "folder": str(out),
        "joints": tracking(swept, imitation.taken, mirror),
        "answered": tracking(swept, answered, mirror),
        "answered_vs_batch_max_deg": round(float(np.max(np.abs(live_answers - batch_answers))), 4),
        "status": outcome.status,
    }
