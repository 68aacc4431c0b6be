"""The self-model's stage of a pipeline: its self-images, its fitting before phase 1, and its direct answer.

:class:`SelfModelStage` is what :class:`~mirror_imitation.experiment.pipeline.Pipeline` does for a
key the robot learns (``--encoder selfmodel:embed|joints``, docs/selfmodel.md): the learner babbles
its self-images (:mod:`~mirror_imitation.experiment.selfimages`), a network is trained on them (or
read from its cache) and fitted into the encoder before the first key is made, and with
``--answer direct`` the twin is answered with the network's own joints. For any other encoder
every step here does nothing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.goals import GoalChooser
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.fitted import FittedFocus
from mirror_imitation.sim import Body

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import RenderWorkersOrCount
    from mirror_imitation.experiment.selfimages import SelfImages
    from mirror_imitation.perception.selfmodel import SelfModelEncoder

_log = logging.getLogger(__name__)


class SelfModelStage:
    """The self-model's steps of a pipeline (mixed into it: it reads the pipeline's config, encoder, goals and focus)."""

    config: ExperimentConfig
    encoder: ImageEncoder
    selfmodel_report: dict[str, Any] | None

    def goal_chooser(self, rng: np.random.Generator, first: bool = True, kind: str | None = None) -> GoalChooser:
        raise NotImplementedError  # the pipeline's

    def learner_focus(self, learner: Body) -> FittedFocus:
        raise NotImplementedError  # the pipeline's

    def self_images(self, learner: Body, render_workers: RenderWorkersOrCount = 0, cache: bool = True) -> SelfImages:
        """The self-images the learner babbles for its self-model (see :mod:`~mirror_imitation.experiment.selfimages`),
        behind the focus fitted to its stream; from the key cache when they are there."""
        from mirror_imitation.experiment.selfimages import self_policy, selfimages

        def chooser(rng: np.random.Generator, kind: str) -> GoalChooser:
            return self.goal_chooser(rng, first=False, kind=kind)

        policy = self_policy(self.config, chooser)
        return selfimages(
            self.config, learner, self.learner_focus(learner), policy, workers=render_workers, cache=cache
        )

    @property
    def selfmodel_encoder(self) -> SelfModelEncoder | None:
        """The self-model this pipeline's keys come from (``None`` for any other encoder)."""
        from mirror_imitation.perception.selfmodel import SelfModelEncoder

        return self.encoder if isinstance(self.encoder, SelfModelEncoder) else None

    def fit_selfmodel(self, learner: Body, render_workers: RenderWorkersOrCount = 0, cache: bool = True) -> None:
        """Fit the self-model before its keys are made: its self-images (made or read from the key cache) and its
        networks (trained, or read from the model cache). Nothing to do for another encoder or once fitted.

        Both caches are used whatever the run's ``--cache`` (as a VAE of another shape is trained once and
        kept); ``cache=False`` makes both anew and keeps neither."""
        encoder = self.selfmodel_encoder
        if encoder is None or encoder.fitted:
            return
        from mirror_imitation.perception.selfmodel_cache import load_or_train, model_report

        images = self.self_images(learner, render_workers, cache)
        model = load_or_train(images, self.config.selfmodel, cache=cache, log_line=_log.debug)
        encoder.fit(model)
        self.selfmodel_report = model_report(model, images.seconds)

    def direct_answer(
        self, learner: Body | None = None, render_workers: RenderWorkersOrCount = 0
    ) -> Callable[[np.ndarray], np.ndarray] | None:
        """With ``--answer direct``, what turns the twin's keys into postures: the self-model's own joints.

        When every key came from the key cache the self-model was never fitted in this run: it is fitted
        here (its self-images and networks read from their caches) from ``learner``."""
        encoder = self.selfmodel_encoder
        if encoder is None or self.config.selfmodel.answer != "direct":
            return None
        if not encoder.fitted:
            if learner is None:
                raise ValueError("a direct answer needs the learner to fit the self-model from (give learner)")
            self.fit_selfmodel(learner, render_workers)
        return encoder.postures_of_keys
