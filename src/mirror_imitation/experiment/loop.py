"""The one loop of a run: phase 1, then the memory's answers to the twin, then the result; sinks watch it.

:func:`run_loop` owns the order of the steps for every mode that gives a
result: ``run`` (through :meth:`~mirror_imitation.experiment.pipeline.Pipeline.run`,
which also serves ``bench``'s whole-run stage) and a study cell's replay
(:func:`~mirror_imitation.apps.study.cells.replay_cell`). What differs between
them is only where phase 1's frames and the twin's keys come from (observed
now, or recorded), which the caller passes in as two functions. Everything
else a mode does with a run (progress bars, the run folder, figures, the
Rerun log) is a :class:`RunSink`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation.core.joints import as_postures
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.keycache import TwinRecording
from mirror_imitation.experiment.parts import phase2_memory
from mirror_imitation.experiment.phase1 import Phase1Event, Phase1Record, Sink
from mirror_imitation.experiment.phase2 import Imitation, answer
from mirror_imitation.experiment.results import RunResult, make_result, twin_fit
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.posture.codec import PostureCodec

if TYPE_CHECKING:
    from mirror_imitation.sim import Body

Phase1Source = Callable[[Sequence[Sink]], "tuple[AssociativeMemory, Phase1Record, bool] | None"]
"""Phase 1 given its sinks: the memory, the record and whether they were made now (not read back), or ``None``
when it cannot give a whole phase 1 (a recording that ended before the memory filled)."""
TwinSource = Callable[[Callable[[int], None]], TwinRecording]
"""The twin's keys for every test set, given a progress callback (told how many images are done)."""


class RunSink:
    """Something that watches a run. Every hook does nothing here; a sink overrides the ones it needs."""

    def phase1_started(self, pairs: int) -> None:
        """Phase 1 begins; it ends when the memory holds ``pairs`` pairs (or at the frame cap)."""

    def phase1_event(self, event: Phase1Event) -> None:
        """One frame of phase 1 and whether its pair was kept."""

    def phase1_done(self, memory: AssociativeMemory, record: Phase1Record, fresh: bool) -> None:
        """Phase 1 is over (``fresh``: made now; else read back from a saved run)."""

    def phase2_started(self, images: int) -> None:
        """Phase 2 begins: the twin shows ``images`` images."""

    def phase2_progress(self, images: int) -> None:
        """``images`` more of the twin's images are answered."""

    def done(
        self, result: RunResult, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
    ) -> None:
        """The run's result, with what made it."""

    def close(self) -> None:
        """The run is over, finished or not (always called)."""


def imitate(
    recording: TwinRecording,
    memory: AssociativeMemory,
    codec: PostureCodec,
    sets: TestSets,
    imitator: Body | None = None,
    direct: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[str, Imitation]:
    """The memory's answer to the twin's keys of every test set, by set key; ``imitator`` takes each posture.

    ``direct`` (keys -> postures): answer with it instead (a self-model's own joints); a key that is not
    finite still gets the memory's answer to it (the mean stored value).
    """
    keep = recording.keep or {}
    out = {}
    for key in sets:
        out[key] = answer(recording.keys[key], memory, codec, keep.get(key), recording.alignment)
        if direct is not None:
            out[key] = direct_imitation(out[key], direct, codec)
        if imitator is not None:
            for posture in out[key].taken:
                imitator.set_posture(posture)
    return out


def direct_imitation(
    memory_answer: Imitation, direct: Callable[[np.ndarray], np.ndarray], codec: PostureCodec
) -> Imitation:
    """``memory_answer`` with every image whose key is finite answered by ``direct(key)`` instead."""
    keys = np.asarray(memory_answer.queries)
    finite = np.isfinite(keys).all(axis=1)
    taken = memory_answer.taken.copy()
    if finite.any():
        taken[finite] = as_postures(direct(keys[finite]))
    return replace(memory_answer, answers=codec.encode(taken), taken=taken)


def run_loop(
    config: ExperimentConfig,
    codec: PostureCodec,
    sets: TestSets,
    phase1: Phase1Source,
    twin: TwinSource,
    sinks: Sequence[RunSink] = (),
    imitator: Body | None = None,
    environment: dict[str, Any] | None = None,
    direct: Callable[[], Callable[[np.ndarray], np.ndarray] | None] | None = None,
    selfmodel: Callable[[], dict[str, Any] | None] | None = None,
) -> RunResult | None:
    """Phase 1, the memory phase 2 reads (calibrated if asked), the answers to the twin, the result.

    ``None`` when ``phase1`` gives none. Each sink is told every step, in the order of ``sinks``, and closed
    at the end whatever happens. ``environment``: the provenance the result carries (a run's; ``None`` in a
    study cell). ``direct`` gives, once the twin's keys are made, what answers them instead of the memory
    (``--answer direct``), and ``selfmodel`` what fitting a self-model measured, for ``metrics.json``.
    """
    try:
        for sink in sinks:
            sink.phase1_started(config.memory.t)
        made = phase1([sink.phase1_event for sink in sinks])
        if made is None:
            return None
        memory, record, fresh = made
        for sink in sinks:
            sink.phase1_done(memory, record, fresh)
        t0 = time.perf_counter()
        reader, calibrated = phase2_memory(config, memory, record, codec)
        for sink in sinks:
            sink.phase2_started(sets.n_shown)

        def progress(images: int) -> None:
            for sink in sinks:
                sink.phase2_progress(images)

        recording = twin(progress)
        imitations = imitate(recording, reader, codec, sets, imitator, direct() if direct else None)
        seconds = time.perf_counter() - t0
        fit = twin_fit(config.body.backend, config.body.twin_backend, [ts.shown for _, ts in sets.items()])
        result = make_result(sets, imitations, memory, codec, record, seconds, config.config_hash(), calibrated, fit)
        if environment is not None:
            result = replace(result, environment=environment)
        report = selfmodel() if selfmodel else None
        if report is not None:
            result = replace(result, selfmodel=report)
        for sink in sinks:
            sink.done(result, memory, record, imitations)
        return result
    finally:
        for sink in sinks:
            sink.close()
