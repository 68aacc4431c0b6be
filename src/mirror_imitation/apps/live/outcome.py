"""What a live run produced (:class:`LiveOutcome`) and its scoring with the batch run's metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mirror_imitation.core.joints import RANGE_SPAN_DEG, nmae_per_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.pipeline import Pipeline
from mirror_imitation.experiment.results import RunResult
from mirror_imitation.experiment.testsets import TestSet, TestSets


@dataclass
class LiveOutcome:
    """What a live run produced."""

    memory: AssociativeMemory
    record: Phase1Record
    sets: TestSets
    imitations: dict[str, Imitation]
    status: str
    clock_s: float
    real_s: float
    phase1_s: float
    agents: list[dict[str, Any]]
    frames_per_movement: list[int]
    dropped_frames: int
    goal_latencies_s: list[float]
    trace_t: np.ndarray
    trace_target: np.ndarray
    trace_imitator: np.ndarray
    failures: list[dict[str, str]] = field(default_factory=list)
    source: str = "twin"
    source_frames: int = 0
    source_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    source_postures: np.ndarray = field(default_factory=lambda: np.zeros((0, 10)))
    source_latents: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    thumbnails: list[np.ndarray] = field(default_factory=list)
    perceived_frames: int = 0
    skipped_frames: int = 0

    @property
    def complete(self) -> bool:
        """Whether the twin showed every posture (or the video played to its end)."""
        if self.source != "twin":
            return self.status == "done"
        return sum(len(i.taken) for i in self.imitations.values()) == self.sets.n_shown

    def lag_s(self, max_lag_s: float = 5.0) -> float | None:
        """The delay (seconds) by which the imitator's movements best follow the twin's target movements.

        The lag maximises the correlation of the two joint velocities (each
        joint scaled by its range), so a constant imitation error does not bias it;
        None when the twin did not move while it was sampled.
        """
        n = len(self.trace_t)
        if n < 4:
            return None
        dt = float(np.median(np.diff(self.trace_t)))
        v_target = np.diff(self.trace_target, axis=0) / RANGE_SPAN_DEG
        v_imitator = np.diff(self.trace_imitator, axis=0) / RANGE_SPAN_DEG
        if not np.any(v_target):
            return None
        m = len(v_target)
        scores = [float(np.sum(v_imitator[k:] * v_target[: m - k])) for k in range(min(int(max_lag_s / dt) + 1, m))]
        return round(int(np.argmax(scores)) * dt, 3)

    def live_metrics(self) -> dict[str, Any]:
        """The live-mode keys of ``metrics.json``."""
        fpm = self.frames_per_movement
        error = nmae_per_posture(self.trace_imitator, self.trace_target) if len(self.trace_t) else np.zeros(0)
        return {
            "status": self.status,
            "complete": self.complete,
            "clock_seconds": round(self.clock_s, 3),
            "real_seconds": round(self.real_s, 2),
            "phase1_clock_seconds": round(self.phase1_s, 3),
            "frames_per_movement_mean": round(float(np.mean(fpm)), 2) if fpm else None,
            "frames_per_movement_median": float(np.median(fpm)) if fpm else None,
            "movements": len(fpm),
            "dropped_frames": self.dropped_frames,
            "perceived_frames": self.perceived_frames,
            "skipped_frames": self.skipped_frames,
            "lag_s": self.lag_s(),
            "frame_to_goal_latency_ms": round(1000 * float(np.mean(self.goal_latencies_s)), 2)
            if self.goal_latencies_s
            else None,
            "error_over_time_mean_percent": round(float(error.mean()), 4) if len(error) else None,
            "agents": self.agents,
            "failures": self.failures,
            "source": self.source,
            "source_frames": self.source_frames,
            "source_frames_imitated": int(len(np.unique(self.source_index))),
        }


def score(pipe: Pipeline, outcome: LiveOutcome) -> RunResult | None:
    """The batch run's metrics over the postures the twin showed (None if none of the main set was shown)."""
    if outcome.sets.main not in outcome.imitations:
        return None
    sets = {}
    for key, imitation in outcome.imitations.items():
        ts = outcome.sets[key]
        n = len(imitation.taken)
        sets[key] = TestSet(
            ts.name,
            ts.shown[:n],
            ts.target[:n],
            None if ts.raw is None else ts.raw[:n],
            None if ts.latents is None else ts.latents[:n],
        )
    record = outcome.record
    imitations = {k: Imitation(np.nan_to_num(v.answers), v.taken) for k, v in outcome.imitations.items()}
    scored = Pipeline(pipe.config, pipe.encoder, pipe.codec, TestSets(sets, outcome.sets.main))
    return scored.score(outcome.memory, record, imitations, outcome.clock_s - outcome.phase1_s)
