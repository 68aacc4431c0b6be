"""One live run: the agents of both phases on one blackboard, run by a clock, and what they measured.

:class:`LiveConfig` holds the knobs that the batch run does not have (the
joint speed, the clock, the duration, the hold of each twin posture, the
simulated cost of each agent, a saved memory to start phase 2 from).
:class:`LiveSession` builds the agents from a
:class:`~mirror_imitation.experiment.pipeline.Pipeline` and runs them:
phase 1 at the mirror until the memory holds t pairs, then phase 2 with the
twin moving through the test postures. :class:`LiveOutcome` is what came
out: the memory, the phase-1 record, the imitation of every posture shown,
the imitation error over time, the lag and each agent's rate.
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.apps.live.agents import AssociationAgent, BabblingAgent, BodyAgent, Shown, TwinDriver
from mirror_imitation.apps.live.blackboard import Blackboard
from mirror_imitation.apps.live.clock import (
    CLOCKS,
    Agent,
    BatchCost,
    Runner,
    SimClock,
    SimClockRunner,
    WallClock,
    WallClockRunner,
)
from mirror_imitation.apps.live.frames import CameraAgent, PerceptionAgent, batch_cost
from mirror_imitation.apps.live.messages import BodyView
from mirror_imitation.apps.live.outcome import LiveOutcome
from mirror_imitation.apps.live.sources import FrameSource
from mirror_imitation.apps.live.topics import IMITATOR_FRAME, LEARNER, MIRROR_FRAME, PHASE, TWIN, TWIN_DONE, TWIN_FRAME
from mirror_imitation.apps.live.user import TwinLook, UserAgent
from mirror_imitation.apps.live.why import THUMBNAILS_FILE, load_thumbnails
from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase1 import Phase1Record, Phase1Recorder, Phase1Step
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.pipeline import Pipeline
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.perception import ImageEncoder

log = logging.getLogger(__name__)

DEFAULT_JOINT_SPEED = 45.0
"""Degrees per second of the fastest joint of a movement (the default)."""
MIN_JOINT_SPEED = 0.1
"""The slowest joint speed a live run may ask for (deg/s): a slower one never gets anywhere."""
MAX_PERCEPTION_BATCH = 256
"""The most frames perception encodes in one call: the frame window waits for that many."""


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _whole(name: str, value: object) -> int:
    if isinstance(value, str) and re.fullmatch(r"\s*[+-]?\d+\s*", value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    return value


@dataclass(frozen=True)
class LiveConfig:
    """The live run's own knobs.

    ``joint_speed`` (deg/s of the fastest joint), ``clock`` (``wall`` or
    ``sim``), ``duration`` (clock seconds; the run stops then at the latest),
    ``hold_s`` (how long the twin holds each test posture after reaching it),
    ``showcase`` (the twin also shows the 8 showcase postures first),
    ``memory`` (start phase 2 from this saved memory), ``game`` (phase 1 is
    the imitation game with the person of the source: a pair when the mean
    absolute frame difference stayed below ``still_threshold`` for
    ``still_frames`` frames), ``render_process``
    (with the wall clock, the cameras render in child processes, because
    PyBullet holds the GIL while it renders), and the simulated
    seconds of each agent's step (measured on this machine, 2 shared cores): ``camera_s`` (a render),
    ``perception_s`` (an encoding; None: 0.1 s for a ViT, 0.005 s for pixels; a batch: :meth:`perception_cost`),
    ``association_s``, ``babbling_s``, ``body_period_s`` (the control tick) and ``driver_period_s`` (how
    often the imitation is sampled). ``perception_batch`` N > 1: in phase 1 perception encodes the mirror's
    newest frame and up to N - 1 unseen ones in one call (:mod:`.frames`; phase 2 wants only the newest).
    """

    joint_speed: float = DEFAULT_JOINT_SPEED
    clock: str = "wall"
    duration: float = 3600.0
    hold_s: float = 2.0
    showcase: bool = True
    memory: str | None = None
    game: bool = False
    still_threshold: float = 2.0
    still_frames: int = 3
    render_process: bool = True
    camera_s: float = 0.055
    perception_s: float | None = None
    association_s: float = 0.002
    babbling_s: float = 0.001
    body_period_s: float = 0.02
    driver_period_s: float = 0.05
    perception_batch: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "joint_speed", _positive("--joint-speed (deg/s of the fastest joint)", self.joint_speed)
        )
        if self.joint_speed < MIN_JOINT_SPEED:
            raise ValueError(f"--joint-speed must be at least {MIN_JOINT_SPEED:g} deg/s, got {self.joint_speed!r}")
        if self.clock not in CLOCKS:
            raise ValueError(f"--clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        _positive("--duration (seconds)", self.duration)
        _positive("--hold (seconds)", self.hold_s)
        for name in ("camera_s", "association_s", "babbling_s", "body_period_s", "driver_period_s"):
            _positive(name, getattr(self, name))
        if self.perception_s is not None:
            _positive("perception_s", self.perception_s)
        _positive("--still-threshold", self.still_threshold)
        object.__setattr__(self, "still_frames", _whole("--still-frames", self.still_frames))
        batch = _whole("--perception-batch (frames per call)", self.perception_batch)
        if batch > MAX_PERCEPTION_BATCH:
            raise ValueError(
                f"--perception-batch (frames per call) must be at most {MAX_PERCEPTION_BATCH}, got {batch}"
            )
        object.__setattr__(self, "perception_batch", batch)

    def perception_cost(self, encoder: ImageEncoder) -> BatchCost:
        """Simulated seconds of n images in one call (:func:`~.frames.batch_cost`; one: ``perception_s``)."""
        pixels = encoder.name.startswith("pixels")
        return batch_cost(encoder, self.perception_s or (0.005 if pixels else 0.1))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data."""
        return asdict(self)


class LiveSession:
    """The agents of one live run on a blackboard, ready to :meth:`run`.

    Args:
        pipe: the experiment's parts (encoder, codec, test sets).
        live: the live knobs.
        memory: a saved memory: phase 1 is skipped.
        display: also render the imitator for a dashboard (phase 2), and let the dashboard's user
            drive the twin (:attr:`user`).
    """

    def __init__(
        self,
        pipe: Pipeline,
        live: LiveConfig,
        memory: AssociativeMemory | None = None,
        display: bool = False,
        source: FrameSource | None = None,
    ) -> None:
        self.pipe, self.live, self.source = pipe, live, source
        self.clock: Callable[[], float] = WallClock() if live.clock == "wall" else SimClock()
        self.board = Blackboard(self.clock)
        self.sets = self._shown_sets()
        self.learned = memory is not None
        self.memory = memory if memory is not None else pipe.new_memory()
        self.recorder = Phase1Recorder()
        self.eager = live.clock == "wall"
        self.learner = pipe.learner()
        self.twin = TwinLook(pipe, self.eager and live.render_process) if source is None else None
        self.user = UserAgent(self.twin, live.driver_period_s) if display and self.twin is not None else None
        self._processes: list[Any] = []
        p1 = pipe.config.phase1
        self.association = AssociationAgent(
            Phase1Step(self.memory, [self.recorder]), pipe.codec, p1.max_frames, live.association_s
        )
        self.driver = TwinDriver(
            self._shows(),
            live.hold_s,
            live.driver_period_s,
            p1.mirror,
            pipe.codec.latent_dim,
            user=self.user is not None,
        )
        if live.game and source is None:
            raise ValueError("the game needs a person to watch: give --source webcam[:N] or --source video FILE")
        self.perception = PerceptionAgent(
            pipe.encoder,
            {1: TWIN_FRAME if live.game else MIRROR_FRAME, 2: TWIN_FRAME},
            live.perception_cost(pipe.encoder),
            pipe.config.perception.focus,
            batch=live.perception_batch,
        )
        learner_view = BodyView(self.learner)
        self.agents: list[Agent] = [
            BodyAgent("learner", REST_POSTURE, live.joint_speed, live.body_period_s, frozenset({1, 2})),
            *self._phase1_agents(learner_view),
            self.perception,
            self.association,
            *self._phase2_agents(),
        ]
        if self.user is not None:
            self.agents.append(self.user)
        if display:
            self.agents.append(
                CameraAgent(
                    "imitator-view",
                    learner_view.render,
                    LEARNER.posture,
                    IMITATOR_FRAME,
                    period=0.2,
                    cost=0.0,
                    phases=frozenset({2}),
                    eager=False,
                )
            )
        self.goals = self.board.subscribe([LEARNER.goal, PHASE])
        if self.learned:
            self.board.write(PHASE, 2, time=0.0)
            if live.memory is not None:
                beside = Path(live.memory).parent / THUMBNAILS_FILE
                self.association.thumbnails = load_thumbnails(beside, len(self.memory))
        self.runner: Runner = self._runner()
        self.status = "running"

    def _render(self, view: BodyView) -> Callable[[np.ndarray], np.ndarray]:
        """Renders a body's posture: in a child process with the wall clock (PyBullet holds the GIL)."""
        if not (self.eager and self.live.render_process):
            return view.render
        from mirror_imitation.apps.live.render import RenderProcess

        process = RenderProcess(
            self.pipe.config.body.backend, view.body.appearance, view.body.camera, getattr(view.body, "scene", None)
        )
        self._processes.append(process)
        return process.render

    def _phase1_agents(self, learner_view: BodyView) -> list[Agent]:
        p1, live = self.pipe.config.phase1, self.live
        if live.game:
            from mirror_imitation.apps.live.game import GameAgent

            game = GameAgent(
                self.association.phase1,
                self.pipe.goal_chooser(np.random.default_rng(p1.seed), first=False),
                threshold=live.still_threshold,
                frames=live.still_frames,
                cost=live.babbling_s,
            )
            return [game]
        babbling = BabblingAgent(self.pipe.babbling_policy(), cost=live.babbling_s)
        camera = CameraAgent(
            "mirror-camera",
            self._render(learner_view),
            LEARNER.posture,
            MIRROR_FRAME,
            period=live.camera_s,
            cost=live.camera_s,
            phases=frozenset({1}),
            eager=self.eager,
            window=live.perception_batch,
        )
        return [babbling, camera]

    def _phase2_agents(self) -> list[Agent]:
        live = self.live
        if self.source is not None:
            from mirror_imitation.apps.live.sources import SourceAgent

            phases = frozenset({1, 2}) if self.live.game else frozenset({2})
            return [SourceAgent(self.source, paced=not self.eager, phases=phases)]
        if self.twin is None:
            raise RuntimeError("a live session without a video or webcam source needs a twin body; none was built")
        camera = CameraAgent(
            "twin-camera",
            self.twin.render,
            TWIN.posture,
            TWIN_FRAME,
            period=live.camera_s,
            cost=live.camera_s,
            phases=frozenset({2}),
            eager=self.eager,
        )
        twin_body = BodyAgent("twin", REST_POSTURE, live.joint_speed, live.body_period_s, frozenset({2}))
        return [twin_body, camera, self.driver]

    def _shown_sets(self) -> TestSets:
        sets = self.pipe.test_sets
        keys = [k for k in sets if k != "showcase" or self.live.showcase]
        return TestSets({k: sets[k] for k in keys}, sets.main)

    def _shows(self) -> list[Shown]:
        return [Shown(key, i, ts.shown[i], ts.target[i]) for key, ts in self.sets.items() for i in range(len(ts.shown))]

    def _stop(self) -> bool:
        return self.board.value(TWIN_DONE, False)

    def _runner(self) -> Runner:
        given = frozenset({PHASE}) if self.learned else frozenset()
        if isinstance(self.clock, SimClock):
            return SimClockRunner(self.board, self.agents, self._stop, self.clock, self.live.duration, given)
        if not isinstance(self.clock, WallClock):
            raise TypeError(f"a live clock is a SimClock or a WallClock, got {type(self.clock).__name__}")
        return WallClockRunner(self.board, self.agents, self._stop, self.clock, self.live.duration, given)

    def run(self) -> LiveOutcome:
        """Run both phases (or phase 2 from the saved memory) until the twin is done, the duration is up,
        an agent fails or Ctrl-C; the outcome of what was done. Call :meth:`close` after."""
        t0 = time.perf_counter()
        status = "done"
        try:
            self.runner.run()
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            if isinstance(self.runner, WallClockRunner):
                self.runner.shutdown()
            self.board.close()
        if self.runner.failures:
            status = "failed"
        elif status == "done" and not self.board.value(TWIN_DONE, False):
            status = "duration"
        self.status = status
        return self._outcome(status, time.perf_counter() - t0)

    def close(self) -> None:
        """Close both bodies (after the run and after the dashboard stopped showing their images)."""
        for process in self._processes:
            process.close()
        self.learner.close()
        if self.twin is not None:
            self.twin.close()
        if self.source is not None:
            self.source.close()

    def _outcome(self, status: str, real_s: float) -> LiveOutcome:
        goals = self.goals.drain()
        phase_entries = [e for e in goals if e.name == PHASE]
        phase1_s = 0.0 if self.learned or not phase_entries else phase_entries[0].time
        latencies = [
            e.time - e.value.frame_time for e in goals if e.name == LEARNER.goal and e.value.frame_time is not None
        ]
        if self.recorder.postures:
            record = self.recorder.record(not self.memory.full, phase1_s)
        else:
            record = Phase1Record(
                np.zeros((0, 10)), np.zeros((0, self.pipe.codec.latent_dim)), np.zeros(0, bool), False, 0.0
            )
        imitations: dict[str, Imitation] = {}
        done = len(self.driver.taken)
        start = 0
        for key, ts in self.sets.items():
            n = max(0, min(len(ts.shown), done - start))
            if n:
                imitations[key] = Imitation(
                    np.stack(self.driver.answers[start : start + n]), np.stack(self.driver.taken[start : start + n])
                )
            start += len(ts.shown)
        phase2_goals = [e.value for e in goals if e.name == LEARNER.goal and e.value.frame_index is not None]
        source_goals = phase2_goals if self.source is not None else []
        trace = self.driver.trace
        fpm = [n for seq, n in sorted(self.association.frames_per_goal.items()) if seq > 0]
        return LiveOutcome(
            memory=self.memory,
            record=record,
            sets=self.sets,
            imitations=imitations,
            status=status,
            clock_s=self.runner.now(),
            real_s=real_s,
            phase1_s=phase1_s,
            agents=self.runner.agent_summary(),
            frames_per_movement=fpm,
            dropped_frames=self.perception.dropped,
            perceived_frames=self.perception.encoded,
            goal_latencies_s=latencies,
            trace_t=np.array([t for t, _, _ in trace]),
            trace_target=np.array([p for _, p, _ in trace]).reshape(-1, 10),
            trace_imitator=np.array([p for _, _, p in trace]).reshape(-1, 10),
            failures=[{"agent": f.agent, "error": f.error} for f in self.runner.failures],
            source="twin" if self.source is None else self.source.spec.describe(),
            source_frames=0 if self.source is None else self._source_agent_frames(),
            source_index=np.array([g.frame_index for g in source_goals], dtype=int),
            source_postures=np.array([g.posture for g in source_goals]).reshape(-1, 10),
            source_latents=np.array([g.latent for g in source_goals]).reshape(-1, self.pipe.codec.latent_dim),
            thumbnails=list(self.association.thumbnails),
        )

    def _source_agent_frames(self) -> int:
        return sum(getattr(a, "index", 0) for a in self.agents if a.name == "source-camera")
