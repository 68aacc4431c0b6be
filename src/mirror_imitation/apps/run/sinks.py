"""What ``run`` does with a run besides computing it: each a sink of the one loop
(:class:`~mirror_imitation.experiment.loop.RunSink`).

- :class:`ProgressBars`: tqdm bars on stderr for phase 1 (pairs) and phase 2 (postures);
- :class:`RunFolder`: the results folder's phase 1 (``memory.npz``, ``phase1.npz``, as soon as phase 1 is
  over, so an interrupted run resumes from it) and ``phase2.npz``; the warning of a frame cap reached;
- :class:`Figures`: the paper's figures in the folder;
- :class:`Metrics`: ``metrics.json``;
- :class:`RerunLog`: the Rerun log of the run (``--rerun``).

The sinks are told the steps in the order ``run`` lists them: ``phase2.npz``, the figures, then
``metrics.json`` (a folder with metrics is a finished run), the Rerun log last.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.run.folder import MEMORY_FILE, METRICS_FILE, PHASE1_FILE, PHASE2_FILE
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config.identity import phase1_json
from mirror_imitation.experiment.goals import frame_goals
from mirror_imitation.experiment.loop import RunSink
from mirror_imitation.experiment.phase1 import Phase1Event, Phase1Record
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.pipeline import Pipeline
from mirror_imitation.experiment.results import RunResult
from mirror_imitation.sim import Body

log = logging.getLogger(__name__)


class ProgressBars(RunSink):
    """tqdm progress bars on stderr (or nothing): phase 1's pairs, then phase 2's postures."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._bar: Any = None

    def _open(self, total: int, desc: str, unit: str) -> None:
        from tqdm import tqdm

        self.close()
        self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not self.enabled, leave=True)

    def phase1_started(self, pairs: int) -> None:
        """Open phase 1's bar."""
        self._open(pairs, "phase 1: mirror", "pair")

    def phase1_event(self, event: Phase1Event) -> None:
        """One more pair on the bar when the frame's pair was kept."""
        if event.kept:
            self._bar.update(1)

    def phase1_done(self, memory: AssociativeMemory, record: Phase1Record, fresh: bool) -> None:
        """Close phase 1's bar."""
        self.close()

    def phase2_started(self, images: int) -> None:
        """Open phase 2's bar."""
        self._open(images, "phase 2: twin", "posture")

    def phase2_progress(self, images: int) -> None:
        """Move phase 2's bar."""
        self._bar.update(images)

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """Close phase 2's bar."""
        self.close()

    def close(self) -> None:
        """Close the open bar, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class RunFolder(RunSink):
    """The results folder ``out``: phase 1 saved as soon as it is made (with each frame's babbling goal, replayed
    on ``learner``), and what phase 2 showed and answered (``phase2.npz``; ``export`` renders both again)."""

    def __init__(self, out: Path, pipe: Pipeline, learner: Body) -> None:
        self.out, self.pipe, self.learner = out, pipe, learner

    def phase1_done(self, memory: AssociativeMemory, record: Phase1Record, fresh: bool) -> None:
        """Save a phase 1 made now (one read back is there already); warn when it stopped at the frame cap."""
        config = self.pipe.config
        if fresh:
            memory.save(self.out / MEMORY_FILE)
            extra = {"config": np.array(phase1_json(config))}
            goals = frame_goals(self.learner, self.pipe.babbling_policy(), record.postures, config.phase1.flip)
            if goals is None:
                log.warning(
                    "the babbling goals of phase 1 could not be replayed; an export of %s will lack them", self.out
                )
            else:
                extra["goals"] = goals
            record.save(self.out / PHASE1_FILE, **extra)
        if record.cap_hit:
            log.warning(
                "phase 1 stopped at the safety cap of %d frames with %d of %d pairs",
                config.phase1.max_frames,
                len(memory),
                config.memory.t,
            )

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """Write ``phase2.npz``: per test set what the twin showed (``<key>.shown``, ``.target``, ``.raw``) and
        what the imitator did (``.taken``, ``.answers``); ``sets`` in order, ``main``. A run keyed by a
        self-model keeps a copy of it (``selfmodel/``, :mod:`~mirror_imitation.apps.run.selfmodel`)."""
        self._keep_selfmodel()
        sets = self.pipe.test_sets
        arrays: dict[str, np.ndarray] = {"sets": np.array(list(sets)), "main": np.array(sets.main)}
        for key, ts in sets.items():
            arrays |= {f"{key}.shown": ts.shown, f"{key}.target": ts.target}
            arrays |= {f"{key}.taken": imitations[key].taken, f"{key}.answers": imitations[key].answers}
            if ts.raw is not None:
                arrays[f"{key}.raw"] = ts.raw
        fileio.write_npz(self.out / PHASE2_FILE, **arrays)

    def _keep_selfmodel(self) -> None:
        """Copy the run's self-model into the folder: the fitted one, or (every key came from the key cache, so
        nothing fitted it) the config's from the model cache; a warning if there is none to copy."""
        encoder = self.pipe.selfmodel_encoder
        if encoder is None:
            return
        model = encoder.model
        if model is None:
            from mirror_imitation.experiment.selfimages import cached_selfmodel

            cached = cached_selfmodel(self.pipe.config)
            model = None if cached is None else cached.model
        if model is None:
            log.warning("the run's self-model is not in the cache any more; %s keeps no copy of it", self.out)
            return
        from mirror_imitation.apps.run.selfmodel import keep_in_run

        keep_in_run(self.out, model, self.pipe.config)


class Metrics(RunSink):
    """``metrics.json`` in ``out``, the last file of a finished run."""

    def __init__(self, out: Path) -> None:
        self.out = out

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """Write ``metrics.json``."""
        fileio.write_json(self.out / METRICS_FILE, result.metrics())


SELFMODEL_FIGURE = "selfmodel_training.png"
"""The self-model's training curve in a run folder (with ``--encoder selfmodel:...``)."""


class Figures(RunSink):
    """The paper's figures of a run in ``out``: the pairs (Fig. 1), the imitations (Fig. 2), phase 2's latents."""

    def __init__(self, out: Path, pipe: Pipeline) -> None:
        self.out, self.pipe = out, pipe

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """Draw every figure."""
        from mirror_imitation.figures import PostureRenderer, plot_imitations, plot_pairs, plot_phase2_latents

        out, config, sets = self.out, self.pipe.config, self.pipe.test_sets
        plot_pairs(record.values, record.kept, out / "fig1_pairs.png")
        selfmodel = self.pipe.selfmodel_encoder
        if selfmodel is not None and selfmodel.model is not None:
            from mirror_imitation.figures import plot_selfmodel_curves

            plot_selfmodel_curves(selfmodel.model.info, out / SELFMODEL_FIGURE)
        show = sets["showcase"]
        main = sets[sets.main]
        first = slice(0, 8)
        twin_body = config.body.twin_backend
        with PostureRenderer(config.body.backend) as render, PostureRenderer(twin_body) as twin_render:
            twin = None if twin_body == config.body.backend else twin_render
            plot_imitations(
                show.shown,
                imitations["showcase"].taken,
                show.target,
                out / "fig2_showcase.png",
                twin_color=config.phase2.color,
                mirror=config.phase1.mirror,
                body=config.body.backend,
                render=render,
                twin_render=twin,
            )
            plot_imitations(
                main.shown[first],
                imitations[sets.main].taken[first],
                main.target[first],
                out / "fig2_heldout.png",
                twin_color=config.phase2.color,
                mirror=config.phase1.mirror,
                body=config.body.backend,
                title=f"The first {len(main.shown[first])} {main.name} postures",
                raw=None if main.raw is None else main.raw[first],
                render=render,
                twin_render=twin,
            )
        target_latents = self.pipe.codec.encode(main.target)
        plot_phase2_latents(memory.values, target_latents, imitations[sets.main].answers, out / "phase2_latents.png")


class RerunLog(RunSink):
    """The Rerun log of a run (``--rerun FILE.rrd``), drawn from the learner and the twin once the run is done."""

    def __init__(self, path: Path, pipe: Pipeline, learner: Body, twin: Body | None) -> None:
        self.path, self.pipe, self.learner, self.twin = path, pipe, learner, twin

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """Write the log."""
        from mirror_imitation.apps.run.rerun_log import shown_of, write_rerun_log

        why = memory if self.pipe.config.selfmodel.answer == "memory" else None  # a direct answer has no weights
        shown = shown_of(self.pipe.test_sets, imitations, why)
        if write_rerun_log(self.path, learner=self.learner, twin=self.twin, record=record, shown=shown) is not None:
            log.info("Rerun recording: %s (open it with: rerun %s)", self.path, self.path)
