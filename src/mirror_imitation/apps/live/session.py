"""One live run: the agents of both phases on one blackboard, run by a clock, and what they measured.

:class:`~mirror_imitation.apps.live.settings.LiveConfig` (re-exported here) holds the knobs that the batch run
does not have.
:class:`LiveSession` builds the agents from a
:class:`~mirror_imitation.experiment.pipeline.Pipeline` and runs them:
phase 1 at the mirror until the memory holds t pairs, then phase 2 with the
twin moving through the test postures. :class:`LiveOutcome` is what came
out: the memory, the phase-1 record, the imitation of every posture shown,
the imitation error over time, the lag and each agent's rate.
"""

from __future__ import annotations

import json
import logging
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.apps.live.agents import AssociationAgent, BabblingAgent, BodyAgent, Shown, TwinDriver
from mirror_imitation.apps.live.blackboard import Blackboard
from mirror_imitation.apps.live.clock import (
    Agent,
    Runner,
    SimClock,
    SimClockRunner,
    WallClock,
    WallClockRunner,
)
from mirror_imitation.apps.live.messages import BodyView
from mirror_imitation.apps.live.outcome import LiveOutcome
from mirror_imitation.apps.live.settings import MAX_PERCEPTION_BATCH, MIN_JOINT_SPEED, LiveConfig
from mirror_imitation.apps.live.sources import FrameSource
from mirror_imitation.apps.live.topics import IMITATOR_FRAME, LEARNER, MIRROR_FRAME, PHASE, TWIN, TWIN_DONE, TWIN_FRAME
from mirror_imitation.apps.live.user import TwinLook, UserAgent
from mirror_imitation.apps.live.vision import CameraAgent, PerceptionAgent
from mirror_imitation.apps.live.why import THUMBNAILS_FILE, load_thumbnails
from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import MAX_T
from mirror_imitation.experiment.phase1 import Phase1Record, Phase1Recorder, Phase1Step
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.pipeline import Pipeline
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.knobs import shown
from mirror_imitation.npzread import check_rows, read_npz
from mirror_imitation.perception.fitted import FittedFocus
from mirror_imitation.posture.codec import MAX_LATENT_DIM

log = logging.getLogger(__name__)

__all__ = ["MAX_PERCEPTION_BATCH", "MIN_JOINT_SPEED", "LiveConfig", "LiveSession", "load_memory"]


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
        selfmodel = pipe.selfmodel_encoder
        if selfmodel is not None and not selfmodel.fitted:
            raise ValueError(
                "the live mode does not train a self-model: fit the pipeline's with a batch run's "
                "(mirror_imitation.apps.live.app.fit_selfmodel) before the session is made"
            )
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
            Phase1Step(self.memory, [self.recorder]),
            pipe.codec,
            p1.max_frames,
            live.association_s,
            frame_step_deg=live.frame_step(p1.step_deg),
            direct=pipe.direct_answer(),
        )
        self.driver = TwinDriver(
            self._shows(),
            live.hold_s,
            live.driver_period_s,
            p1.mirror,
            pipe.codec.latent_dim,
            user=self.user is not None,
            key_of_answer=lambda: self.association.last_key,
        )
        if live.game and source is None:
            raise ValueError("the game needs a person to watch: give --source webcam[:N] or --source video FILE")
        self.perception = PerceptionAgent(
            pipe.encoder,
            {1: TWIN_FRAME if live.game else MIRROR_FRAME, 2: TWIN_FRAME},
            live.perception_cost(pipe.encoder),
            pipe.config.perception.focus,
            batch=live.perception_batch,
            fitted=self._fitted_focus,
        )
        for frame in (MIRROR_FRAME, TWIN_FRAME):  # fitted before the clock starts, as the batch run does
            self._fitted_focus(frame)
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
        self.interrupt: KeyboardInterrupt | None = None
        """What stopped the run if it was interrupted (a ``Terminated`` for SIGTERM)."""

    def add_agent(self, agent: Agent) -> None:
        """Add an agent (before :meth:`run`): a scripted user, a probe."""
        self.agents.append(agent)
        self.runner = self._runner()

    def _fitted_focus(self, frame: str) -> FittedFocus | None:
        """The focus of a simulated camera, fitted from a warm-up as the batch run fits it: the mirror's from the
        learner's babbling warm-up, the twin's from the twin's (``None`` for a person: a running focus)."""
        if self.pipe.focus.name == "none" or self.live.game:
            return None
        if frame == MIRROR_FRAME:
            return self.pipe.learner_focus(self.learner)
        if frame == TWIN_FRAME and self.twin is not None:
            return self.twin.focus(self.learner)
        return None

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
        except KeyboardInterrupt as err:
            status = "interrupted"
            self.interrupt = err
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
                keys = self.driver.keys[start : start + n]
                imitations[key] = Imitation(
                    np.stack(self.driver.answers[start : start + n]),
                    np.stack(self.driver.taken[start : start + n]),
                    queries=np.stack(keys) if keys and all(k is not None for k in keys) else None,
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
            skipped_frames=self.association.skipped,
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


def load_memory(path: str | Path, pipe: Pipeline) -> AssociativeMemory:
    """A saved memory for phase 2, checked against the keys (dimension, and the encoder's name with the focus)
    and the posture model (its values' dimension, and values it decodes to finite postures)."""
    _check_sizes(Path(path), pipe)
    memory = AssociativeMemory.load(path, expected_key_dim=pipe.encoder.dim, expected_encoder=pipe.key_name)
    if len(memory) == 0:
        raise ValueError(f"{path} holds no pairs; phase 2 needs a memory that phase 1 filled")
    if memory.value_dim != pipe.codec.latent_dim:
        raise ValueError(
            f"{path} holds values of dimension {memory.value_dim}, but this run's posture model gives "
            f"{pipe.codec.latent_dim}; give the posture settings the memory was made with, or run phase 1 again"
        )
    with np.errstate(all="ignore"):
        postures = np.asarray(pipe.codec.decode(memory.values), dtype=np.float64)
    if not np.isfinite(postures).all():
        raise ValueError(
            f"{path} holds values the posture model cannot turn into postures (the largest |value| is "
            f"{float(np.abs(memory.values).max()):.3g}; they decode to numbers that are not finite); run phase 1 again"
        )
    return memory


MAX_META_NUMBERS = 1 << 14
"""The most 8-byte units a memory file's metadata (one JSON string, a few hundred bytes) may declare."""


def _check_sizes(path: Path, pipe: Pipeline) -> None:
    """Refuse a memory file whose metadata or declared array sizes a live run cannot take, from its headers,
    before its arrays are read: a capacity beyond ``--t``'s limit, or more rows or wider ones than that.

    Anything else wrong with the file is left to :meth:`AssociativeMemory.load`, which says what it is.
    """
    if not path.is_file():
        return
    try:
        check_rows(path, 1, "a memory file's metadata is", {"meta": MAX_META_NUMBERS})
        meta = json.loads(str(read_npz(path, ["meta"])["meta"][0]))
        capacity = meta["capacity"]
    except (OSError, ValueError, KeyError, IndexError, TypeError, RecursionError, zipfile.BadZipFile):
        return
    if isinstance(capacity, bool) or not isinstance(capacity, int) or not 1 <= capacity <= MAX_T:
        raise ValueError(
            f"{path} holds a memory of capacity {shown(capacity)} (the 'capacity' of its metadata); a memory "
            f"holds 1 to {MAX_T:,} pairs: the file is damaged, re-create it with a live run without --memory"
        )
    widths = {"keys": pipe.encoder.dim, "values": MAX_LATENT_DIM}
    check_rows(path, capacity, "its capacity (the 'capacity' of its metadata) holds", widths)
