"""The experiment as one pipeline of swappable parts, built from a config.

:func:`build` turns an :class:`~mirror_imitation.experiment.config.ExperimentConfig`
into a :class:`Pipeline`: the encoder, the posture codec and the test sets
(everything that can fail is built here, before a run writes anything), and
the methods that make the bodies, the memory, and run phase 1, phase 2 and
the scoring. The batch ``run``, the studies and the live mode all use it, so
none of them carries its own copy of the experiment.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.frames import Frame
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser, babble
from mirror_imitation.experiment.keycache import StreamFrames, TwinRecording, load_twin, write_twin
from mirror_imitation.experiment.loop import RunSink, imitate, run_loop
from mirror_imitation.experiment.parts import (
    babbling_repertoire,
    build_encoder,
    learner_body,
    load_codec,
    load_test_sets,
    make_memory,
    phase2_memory,
    twin_body,
)
from mirror_imitation.experiment.phase1 import Phase1Record, Sink, observe_in, record_frames, run_phase1
from mirror_imitation.experiment.phase2 import Imitation, twin_sets_kept
from mirror_imitation.experiment.results import RunResult, make_result, twin_fit
from mirror_imitation.experiment.selfstage import SelfModelStage
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.focus import FittedFocus, FocusSpec, fit_focus, parse_focus, reference_of
from mirror_imitation.perception.focused import FocusedEncoder, focused_name
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import Body

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import RenderWorkersOrCount


@dataclass
class Pipeline(SelfModelStage):
    """The parts of one experiment and the steps that use them.

    ``encoder`` is the bare encoder; each stream (phase 1's, the twin's) is
    encoded behind the config's focus fitted to that stream
    (:meth:`learner_encoder`, :meth:`twin_encoder`; the bare encoder for ``none``).
    """

    config: ExperimentConfig
    encoder: ImageEncoder
    codec: PostureCodec
    test_sets: TestSets
    _fitted: dict[str, FittedFocus] = field(default_factory=dict, repr=False, compare=False)
    selfmodel_report: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    """What fitting the self-model measured (its errors on its own frames, seconds, ms a frame), once fitted."""

    @property
    def focus(self) -> FocusSpec:
        """The config's focus, parsed."""
        return parse_focus(self.config.perception.focus)

    @property
    def key_name(self) -> str:
        """The name of this pipeline's keys: the encoder's, with the focus when there is one."""
        return focused_name(self.encoder.name, self.focus.canonical)

    def learner_focus(self, learner: Body) -> FittedFocus:
        """The focus fitted to phase 1's stream from the learner's own babbling warm-up (fitted once)."""
        if "learner" not in self._fitted:
            from mirror_imitation.experiment.warmup import learner_warmup_rng, render_warmup

            spec = self.focus
            images = masks = None
            if spec.warmup:
                chooser = self.goal_chooser(learner_warmup_rng(self.config), first=False)
                postures = chooser.postures(learner.posture, spec.candidates)
                images, masks = render_warmup(learner, postures, spec.needs_masks)
            self._fitted["learner"] = fit_focus(spec, images, masks)
        return self._fitted["learner"]

    def twin_focus(self, twin: Body, learner: Body | None = None) -> FittedFocus:
        """The focus fitted to the twin's stream from its warm-up (aligned to phase 1's when asked)."""
        from mirror_imitation.experiment.warmup import render_warmup, twin_warmup_postures

        spec = self.focus
        images = masks = reference = None
        if spec.warmup:
            postures = twin_warmup_postures(self.config, self.codec, spec.candidates)
            images, masks = render_warmup(twin, postures, spec.needs_masks)
        if spec.name == "align":
            if learner is None:
                raise ValueError("the align focus needs phase 1's learner to align the twin's view to")
            reference = reference_of(self.learner_focus(learner))
        return fit_focus(spec, images, masks, reference)

    def stream_encoder(self, fitted: FittedFocus) -> ImageEncoder:
        """The encoder of one stream: the bare encoder for ``none``, else behind ``fitted``."""
        if self.focus.name == "none":
            return self.encoder
        return FocusedEncoder(self.encoder, fitted)

    def learner(self) -> Body:
        """The learner at the mirror (:func:`~mirror_imitation.experiment.parts.learner_body`)."""
        return learner_body(self.config)

    def twin(self) -> Body:
        """The twin seen through the imitator's camera (:func:`~mirror_imitation.experiment.parts.twin_body`)."""
        return twin_body(self.config)

    def new_memory(self) -> AssociativeMemory:
        """An empty memory for the config (see :func:`make_memory`), keyed by this encoder."""
        return make_memory(self.config, self.encoder.dim, self.codec, self.key_name)

    def goal_chooser(self, rng: np.random.Generator, first: bool = True, kind: str | None = None) -> GoalChooser:
        """The config's babbling goals drawn from ``rng`` (``first``: the showcase postures first, with
        ``present_test``; ``kind``: goals of another kind than phase 1's)."""
        p1 = self.config.phase1
        shown = self.test_sets["showcase"].latents if first and p1.present_test else None
        kind = kind or p1.goals
        return GoalChooser(
            self.codec,
            rng,
            kind=kind,
            latent_range=p1.latent_range,
            repertoire=babbling_repertoire(self.config, kind),
            cover=p1.cover_candidates,
            first=shown,
        )

    def babbling_policy(self, rng: np.random.Generator | None = None) -> BabblingPolicy:
        """How the learner babbles: the config's goals (from ``rng``, default the phase-1 seed), path and step."""
        p1 = self.config.phase1
        chooser = self.goal_chooser(np.random.default_rng(p1.seed) if rng is None else rng)
        return BabblingPolicy(chooser, p1.step_deg, p1.path)

    def babble(self, learner: Body) -> Iterator[np.ndarray]:
        """The postures ``learner`` takes as it babbles with the config's seed, step, path and goals."""
        return babble(learner, self.babbling_policy())

    def phase1(
        self,
        learner: Body,
        memory: AssociativeMemory,
        sinks: Sequence[Sink] = (),
        render_workers: RenderWorkersOrCount = 0,
        cache: bool = False,
    ) -> Phase1Record:
        """Babble at the mirror until ``memory`` is full (or the frame cap).

        ``render_workers`` > 0 renders in that many processes while this one
        encodes: the same record bit for bit, sooner. With ``cache`` the frames
        recorded in the key cache for this stream are replayed and only the
        frames beyond them are rendered and encoded (then added to the cache):
        the same record bit for bit.
        """
        if cache:
            frames = StreamFrames(self.config, self.encoder.dim, self.key_name)
            source = self.stream_frames(learner, frames, self.config.phase1.max_frames, render_workers)
            record = record_frames(source, memory, sinks, keep_keys=self.config.memory.calibrate == "frames")
            frames.save()
            return record
        self.fit_selfmodel(learner, render_workers)
        return run_phase1(
            learner,
            self.stream_encoder(self.learner_focus(learner)),
            self.codec,
            memory,
            policy=self.babbling_policy(),
            max_frames=self.config.phase1.max_frames,
            sinks=sinks,
            render_workers=render_workers,
            backend=self.config.body.backend,
            keep_keys=self.config.memory.calibrate == "frames",
            flip=self.config.phase1.flip,
            masks=self.focus.needs_masks,
        )

    def stream_frames(
        self, learner: Body, frames: StreamFrames, limit: int, render_workers: RenderWorkersOrCount = 0
    ) -> Iterator[Frame]:
        """Up to ``limit`` frames of the babbling stream: ``frames``' recorded ones, then new ones observed
        (behind the focus fitted to this stream)."""
        encoder = self.stream_encoder(self.learner_focus(learner))
        start = learner.posture.copy()

        def restart() -> Iterator[np.ndarray]:
            learner.set_posture(start)
            return self.babble(learner)

        def observe(stream: Iterator[np.ndarray], n: int) -> Iterator[Frame]:
            self.fit_selfmodel(learner, render_workers)  # only when frames are to be encoded (it keeps the posture)
            flip, backend = self.config.phase1.flip, self.config.body.backend
            return observe_in(
                learner,
                encoder,
                self.codec,
                stream,
                limit=n,
                render_workers=render_workers,
                backend=backend,
                flip=flip,
                masks=self.focus.needs_masks,
            )

        return frames.frames(restart, observe, limit)

    def for_phase2(self, memory: AssociativeMemory, record: Phase1Record) -> tuple[AssociativeMemory, float | None]:
        """The memory phase 2 reads (see :func:`~mirror_imitation.experiment.parts.phase2_memory`) and the scale
        calibration chose, if any."""
        return phase2_memory(self.config, memory, record, self.codec)

    def cached_twin_keys(self) -> dict[str, np.ndarray] | None:
        """The twin's keys for every test set from the key cache, if they are there and sound."""
        found = self.cached_twin()
        return None if found is None else found.keys

    def cached_twin(self) -> TwinRecording | None:
        """The twin's recording (keys, and behind a focus keep fractions) from the key cache, if sound."""
        sizes = {key: len(ts.shown) for key, ts in self.test_sets.items()}
        return load_twin(self.config, sizes, self.encoder.dim)

    def twin_keys(
        self,
        progress: Callable[[int], None] | None = None,
        render_workers: RenderWorkersOrCount = 0,
        cache: bool = False,
        twin: Body | None = None,
    ) -> dict[str, np.ndarray]:
        """The twin's keys for every test set, by set key; with ``cache`` read from (or added to) the key cache.

        ``twin`` is the twin body to render (built here, and closed, if none
        is given and the keys are not cached). ``render_workers`` > 0 renders
        it in that many processes while this one encodes (see
        :func:`~mirror_imitation.experiment.phase2.twin_keys`).
        """
        return self.twin_recording(progress, render_workers, cache, twin).keys

    def twin_recording(
        self,
        progress: Callable[[int], None] | None = None,
        render_workers: RenderWorkersOrCount = 0,
        cache: bool = False,
        twin: Body | None = None,
        learner: Body | None = None,
    ) -> TwinRecording:
        """:meth:`twin_keys` with, behind a focus, each image's keep fraction; ``learner``: phase 1's body,
        whose stream ``align`` aligns the twin's to (built here when needed and not given)."""
        sets = self.test_sets
        found = self.cached_twin() if cache else None
        if found is not None:
            if progress:
                progress(sets.n_shown)
            return found
        backend = self.config.body.twin_backend
        body = twin or self.twin()
        unfitted = self.selfmodel_encoder is not None and not self.selfmodel_encoder.fitted
        own = self.learner() if learner is None and (self.focus.name == "align" or unfitted) else None
        try:
            self.fit_selfmodel(learner or own, render_workers)  # type: ignore[arg-type]
            fitted = self.twin_focus(body, learner or own)
            encoder = self.stream_encoder(fitted)
            shown = twin_sets_kept(
                body,
                [ts.shown for _, ts in sets.items()],
                encoder,
                render_workers=render_workers,
                backend=backend,
                progress=progress,
                masks=self.focus.needs_masks,
            )
            kept = dict(zip(list(sets), shown, strict=True))
        finally:
            if twin is None:
                body.close()
            if own is not None:
                own.close()
        keep = {k: v[1] for k, v in kept.items() if v[1] is not None}
        recording = TwinRecording({k: v[0] for k, v in kept.items()}, keep or None, fitted.alignment())
        if cache:
            write_twin(self.config, recording)
        return recording

    def phase2(
        self,
        imitator: Body,
        memory: AssociativeMemory,
        progress: Callable[[int], None] | None = None,
        render_workers: RenderWorkersOrCount = 0,
        cache: bool = False,
        twin: Body | None = None,
    ) -> tuple[dict[str, Imitation], float]:
        """The twin shows every test set; the imitations by set key, and the seconds taken.

        ``render_workers``, ``cache`` and ``twin`` as for :meth:`twin_keys`; none changes a result. The
        twin's stream is focused by the focus fitted to its warm-up (``imitator`` is phase 1's learner).
        """
        t0 = time.perf_counter()
        recording = self.twin_recording(progress, render_workers, cache, twin, imitator)
        out = imitate(
            recording, memory, self.codec, self.test_sets, imitator, self.direct_answer(imitator, render_workers)
        )
        return out, time.perf_counter() - t0

    def run(
        self,
        sinks: Sequence[RunSink] = (),
        *,
        learner: Body | None = None,
        twin: Body | None = None,
        render_workers: RenderWorkersOrCount = 0,
        cache: bool = False,
        saved: tuple[AssociativeMemory, Phase1Record] | None = None,
        environment: dict[str, Any] | None = None,
    ) -> RunResult:
        """The whole run through :func:`~mirror_imitation.experiment.loop.run_loop`: phase 1 (or ``saved``, a
        phase 1 read back), the answers to the twin, the result; ``sinks`` watch it.

        ``learner`` and ``twin`` are built here (and closed) when not given; ``render_workers`` and ``cache``
        as for :meth:`phase1` and :meth:`twin_keys` (neither changes a result); ``environment``: the provenance
        the result carries.
        """
        body = learner or self.learner()

        def phase1(events: Sequence[Sink]) -> tuple[AssociativeMemory, Phase1Record, bool]:
            if saved is not None:
                return (*saved, False)
            memory = self.new_memory()
            return memory, self.phase1(body, memory, events, render_workers, cache), True

        def twin_keys(progress: Callable[[int], None]) -> TwinRecording:
            return self.twin_recording(progress, render_workers, cache, twin, body)

        try:
            result = run_loop(
                self.config,
                self.codec,
                self.test_sets,
                phase1,
                twin_keys,
                sinks,
                imitator=body,
                environment=environment,
                direct=lambda: self.direct_answer(body, render_workers),
                selfmodel=lambda: self.selfmodel_report,
            )
        finally:
            if learner is None:
                body.close()
        if result is None:  # a phase 1 made now is always whole
            raise RuntimeError("phase 1 gave no record")
        return result

    def score(
        self,
        memory: AssociativeMemory,
        record: Phase1Record,
        imitations: dict[str, Imitation],
        phase2_s: float,
        calibrated: float | None = None,
    ) -> RunResult:
        """The typed result of a run (``calibrated``: the scale self-calibration chose; with a twin of another shape its fit)."""
        body, sets, hashed = self.config.body, self.test_sets, self.config.config_hash()
        fit = twin_fit(body.backend, body.twin_backend, [ts.shown for _, ts in sets.items()])
        return make_result(sets, imitations, memory, self.codec, record, phase2_s, hashed, calibrated, fit)


def build(config: ExperimentConfig) -> Pipeline:
    """Check the config against this machine and build every part that can fail before a run starts."""
    config.check_files()
    encoder = build_encoder(config)
    codec = load_codec(config)
    return Pipeline(config, encoder, codec, load_test_sets(config, codec))
