"""The parts of a run, each built from a config: the image encoder, the posture codec, the test sets, the memory
(and the memory phase 2 reads).

:func:`~mirror_imitation.experiment.pipeline.build` builds them into a
:class:`~mirror_imitation.experiment.pipeline.Pipeline`; a study's replay
builds only the ones it needs (a codec, the test sets, an empty memory).
"""

from __future__ import annotations

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.calibration import calibrate
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.phase1 import ENCODE_CHUNK, Phase1Record
from mirror_imitation.experiment.testsets import TestSets, build_test_sets
from mirror_imitation.perception import ImageEncoder, make_encoder
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.posture.models import make_codec
from mirror_imitation.sim import Body, make_body
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import look, parse_scene, twin_look


def build_encoder(config: ExperimentConfig) -> ImageEncoder:
    """The image encoder F of a config (per image half, right arm's first, when the memory is per arm).

    A self-model (``selfmodel:embed|joints``) comes unfitted, named by everything that decides it: the
    pipeline fits it before phase 1 (:meth:`~mirror_imitation.experiment.pipeline.Pipeline.fit_selfmodel`).
    """
    if config.uses_selfmodel:
        from mirror_imitation.experiment.config.identity import selfmodel_spec, spec_hash
        from mirror_imitation.perception.selfmodel import SelfModelEncoder

        kind = config.perception.encoder.partition(":")[2] or "embed"
        name = f"selfmodel:{kind}@{spec_hash(selfmodel_spec(config))}"
        return SelfModelEncoder(kind, config.selfmodel.embed, mirrored=config.phase1.mirror, name=name)
    encoder = make_encoder(config.perception.encoder, pooling=config.perception.pooling, batch_size=ENCODE_CHUNK)
    if config.memory.per_arm:
        return HalvesEncoder(encoder, mirrored=config.phase1.mirror)
    return encoder


def learner_body(config: ExperimentConfig) -> Body:
    """The learner (of ``body.backend``) at the mirror in ``phase1.scene``; sees itself flipped when ``phase1.mirror``,
    through its eye ``body.eye`` metres to its right (the camera stands where the mirror puts the eye's image)."""
    appearance, scene = look(parse_scene(config.phase1.scene))
    camera = Camera(mirror=config.phase1.mirror, offset=(0.0, config.body.eye, 0.0))
    return make_body(config.body.backend, appearance, camera, scene)


def twin_body(config: ExperimentConfig) -> Body:
    """The twin (of ``body.twin_backend``) in ``phase2.scene``, seen through the imitator's camera (with the view
    offset); ``phase2.color`` and ``phase2.background`` win over the scene's when they are not the defaults
    (:func:`~mirror_imitation.sim.scene.twin_look`).

    The imitator's eye ``body.eye`` (+: its right) faces the twin, so it sits on the twin's other side (-y of the
    twin's frame); at the mirror the reflected eye keeps its side (:func:`learner_body`)."""
    p2 = config.phase2
    appearance, scene = twin_look(parse_scene(p2.scene), p2.color, p2.background)
    x, y, z = p2.camera_offset
    return make_body(config.body.twin_backend, appearance, Camera(offset=(x, y - config.body.eye, z)), scene)


def load_codec(config: ExperimentConfig) -> PostureCodec:
    """The posture codec (H, G) of a config (see :func:`~mirror_imitation.posture.models.make_codec`)."""
    p = config.posture
    codec = make_codec(p.model, p.vae_dir, p.latent_dim, p.vae_per_arm)
    if config.memory.per_arm and codec.arm_blocks is None:
        raise ValueError(
            f"the posture model {codec.name} has no arm blocks, so it cannot be associated per arm; "
            "use a VAE trained with --per-arm, posture_model identity, or drop per_arm"
        )
    return codec


def babbling_repertoire(config: ExperimentConfig, kind: str | None = None) -> np.ndarray | None:
    """The robot's motor repertoire for ``postures`` and ``cover`` goals: the dataset's train split (else None).

    ``kind``: the goals' kind (default: phase 1's)."""
    if (kind or config.phase1.goals) == "latent":
        return None
    from mirror_imitation.posture.babbling import load_or_build

    return load_or_build(config.dataset_config()).train


def make_memory(config: ExperimentConfig, key_dim: int, codec: PostureCodec, encoder: str) -> AssociativeMemory:
    """An empty memory for the config's t, rule, d, d_phase1 and eps (per arm if asked), for keys of ``encoder``."""
    m = config.memory
    return AssociativeMemory(
        key_dim,
        codec.latent_dim,
        rule=m.rule,
        d=m.d,
        eps=m.eps,
        capacity=m.t,
        encoder=encoder,
        value_blocks=codec.arm_blocks if m.per_arm else None,
        d_phase1=m.d_phase1,
    )


def load_test_sets(config: ExperimentConfig, codec: PostureCodec) -> TestSets:
    """The showcase postures and the held-out (or the user's) postures of a config."""
    p2 = config.phase2
    split = None
    if not p2.postures_file:
        from mirror_imitation.posture.babbling import load_or_build

        split = load_or_build(config.dataset_config()).test
    return build_test_sets(
        codec,
        mirror=config.phase1.mirror,
        postures_file=p2.postures_file,
        split_postures=split,
        n_test=p2.n_test,
        test_seed=p2.test_seed,
        split=p2.split,
        twin_shows=p2.twin_shows,
    )


def phase2_memory(
    config: ExperimentConfig, memory: AssociativeMemory, record: Phase1Record, codec: PostureCodec
) -> tuple[AssociativeMemory, float | None]:
    """The memory phase 2 reads: ``memory`` itself, or with ``memory.calibrate`` a copy at the scale
    the robot chose from its own phase-1 frames (see :mod:`~mirror_imitation.experiment.calibration`)."""
    method = config.memory.calibrate
    if method == "none":
        return memory, None
    chosen = calibrate(memory, record, codec, method)
    return memory.rescaled(chosen.d), chosen.d
