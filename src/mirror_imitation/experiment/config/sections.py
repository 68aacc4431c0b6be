"""The config's sections: one frozen, self-validating dataclass per component, and their registry.

:class:`MemoryConfig`, :class:`PerceptionConfig`, :class:`BodyConfig` and
:class:`PostureConfig` are here; the phases' sections are in
:mod:`~mirror_imitation.experiment.config.phases`, the self-model's in
:mod:`~mirror_imitation.experiment.config.selfmodel`. :data:`SECTIONS` names
them all; :data:`FIELDS` (flat names) and :data:`LATER_DEFAULTS` (knobs that
joined after configs were first hashed) are read from their knobs. The
encoder, pooling, rule and body names are checked against their registries, never against a list kept here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from mirror_imitation.core.memory import resolve_scale
from mirror_imitation.core.rules import RULES
from mirror_imitation.experiment.config.phases import Phase1Config, Phase2Config
from mirror_imitation.experiment.config.selfmodel import SelfModelConfig
from mirror_imitation.knobs import check_knobs, flat_fields, knob, later_defaults
from mirror_imitation.perception import check_encoder_spec
from mirror_imitation.perception.focus import canonical_focus
from mirror_imitation.posture.codec import check_latent_dim
from mirror_imitation.posture.models import POSTURE_MODELS
from mirror_imitation.sim import BODIES
from mirror_imitation.sim.camera import check_eye

CALIBRATIONS = ("none", "frames", "loo")
"""How the robot may pick d for phase 2 itself (``none``: it uses ``d``)."""
MAX_T = 100_000
"""The most pairs a memory may be asked to collect."""


def parse_d(value: object) -> float | str:
    """``d``: ``"sqrt"``, ``"1/n"`` or a positive number (a numeric string is read as a number)."""
    if value in ("sqrt", "1/n"):
        return str(value)
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError as err:
            raise ValueError(f"d must be 'sqrt', '1/n' or a positive number, got {value!r}") from err
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"d must be a positive number (or 'sqrt', '1/n'), got {value!r}")
    resolve_scale(float(value), 1)
    return float(value)


@dataclass(frozen=True)
class MemoryConfig:
    """The associative memory: ``t`` pairs at most, ``rule`` with scale ``d``, phase-1 accuracy ``eps``.

    ``d_phase1`` is the scale of phase 1's novelty test (None: ``d``; the
    authors' code used 50 there and sqrt(384) in phase 2). ``per_arm``
    associates each arm on its own: keys of each image half, one value block
    per arm (needs a posture model with arm blocks). ``calibrate`` lets the
    robot pick d for phase 2 itself after phase 1, with no outside labels:
    ``frames`` by its error on its own mirror frames that it did not keep,
    ``loo`` by leave-one-out on the stored pairs (``none``: use ``d``).
    """

    t: int = field(default=100, metadata=knob("--t", help="number of pairs to collect", minimum=1))
    d: float | str = field(
        default="sqrt",
        metadata=knob("--d", help="scale of the association: sqrt, 1/n or a number", check=parse_d, metavar="D"),
    )
    eps: float = field(default=0.2, metadata=knob("--eps", help="phase-1 accuracy in latent units"))
    rule: str = field(
        default="dot",
        metadata=knob("--rule", help="association rule: dot (paper), cosine, rbf, zcosine", metavar="RULE"),
    )
    d_phase1: float | str | None = field(
        default=None,
        metadata=knob(
            "--d-phase1",
            metavar="D",
            help="scale of phase 1's novelty test (the authors' code used 50)",
            unset="d",
            later=True,
        ),
    )
    per_arm: bool = field(
        default=False,
        metadata=knob(
            "--per-arm",
            help="associate each arm on its own: keys of each image half, one value block per arm",
            later=True,
        ),
    )
    calibrate: str = field(
        default="none",
        metadata=knob(
            "--calibrate",
            help="the robot picks d for phase 2 itself: by its own unkept mirror frames, or leave-one-out",
            choices=CALIBRATIONS,
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "memory")
        if self.t > MAX_T:
            raise ValueError(f"memory.t (--t, the pairs to collect) must be at most {MAX_T}, got {self.t}")
        if self.d_phase1 is not None:
            object.__setattr__(self, "d_phase1", parse_d(self.d_phase1))
        if not isinstance(self.rule, str) or self.rule not in RULES:
            raise ValueError(f"unknown association rule {self.rule!r}; rules: {', '.join(RULES.names())}")


@dataclass(frozen=True)
class PerceptionConfig:
    """The image encoder F: a registered ``encoder`` spec and its ``pooling``, and the ``focus``
    between the camera and the encoder (a spec of :func:`~mirror_imitation.perception.focus.parse_focus`,
    stored in its canonical form with every parameter; ``none``: the image as it is)."""

    encoder: str = field(
        default="dinov2-vits14",
        metadata=knob(
            "--encoder", help="image encoder: dinov2-vits14, pixels[:S], random-vit, onnx:PATH", metavar="NAME"
        ),
    )
    pooling: str = field(
        default="cls",
        metadata=knob("--pooling", help="ViT pooling: cls, mean, grid:G, cls+mean, body, bodygrid:G", metavar="P"),
    )
    focus: str = field(
        default="none",
        metadata=knob(
            "--focus",
            help="find the body before encoding: none, motion, align, saliency, oracle [:key=value,...]",
            metavar="SPEC",
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "perception")
        check_encoder_spec(self.encoder, self.pooling)
        object.__setattr__(self, "focus", canonical_focus(self.focus))


@dataclass(frozen=True)
class BodyConfig:
    """The body backends (names in :data:`mirror_imitation.sim.BODIES`): the learner's and the twin's.

    ``twin`` None (or the learner's own) is a twin of the learner's body, as
    before the twin could differ.
    """

    backend: str = field(
        default="pybullet-icub", metadata=knob("--body", help="body backend", name="body", metavar="NAME")
    )
    twin: str | None = field(
        default=None,
        metadata=knob(
            "--twin-body",
            help="the twin's body backend (the learner keeps --body), e.g. mujoco-humanoid",
            name="twin_body",
            unset="the learner's --body",
            metavar="NAME",
            later=True,
        ),
    )
    eye: float = field(
        default=0.0,
        metadata=knob(
            "--eye",
            help="the camera's sideways shift in metres, in both phases (an iCub eye: -0.034 left, 0.034 right)",
            check=check_eye,
            metavar="Y",
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "body")
        for name, value in (("body", self.backend), ("twin_body", self.twin)):
            if (value is not None or name == "body") and (not isinstance(value, str) or value not in BODIES):
                raise ValueError(f"unknown {name} backend {value!r}; backends: {', '.join(BODIES.names())}")
        if self.twin == self.backend:
            object.__setattr__(self, "twin", None)  # the learner's own body: named and hashed as before

    @property
    def twin_backend(self) -> str:
        """The twin's body backend: ``twin``, or the learner's own."""
        return self.twin or self.backend


@dataclass(frozen=True)
class PostureConfig:
    """The posture model and the babbling dataset.

    ``model`` is ``vae`` or ``identity`` (the joint angles themselves, the
    control). A VAE is the folder ``vae_dir``, or else the one of latent
    dimension ``latent_dim`` (k) and ``vae_per_arm`` (one latent block per
    arm): the packaged one for k=2, the paper's, and for other settings one
    trained with ``train-vae``'s defaults on first use and cached. The
    dataset is ``dataset_n`` postures built with ``dataset_seed``; its last
    sixth is the test split.
    """

    vae_dir: str | None = field(
        default=None, metadata=knob("--vae", help="VAE folder", name="vae_dir", unset="the packaged VAE", metavar="DIR")
    )
    dataset_seed: int = field(default=0, metadata=knob(None, help="seed of the babbling dataset", minimum=0))
    dataset_n: int = field(
        default=60_000, metadata=knob(None, help="postures in the babbling dataset (a multiple of 4)", minimum=24)
    )
    model: str = field(
        default="vae",
        metadata=knob(
            "--posture-model",
            help="vae or identity: the joint angles themselves, the control that shows what the VAE costs",
            name="posture_model",
            choices=POSTURE_MODELS,
            later=True,
        ),
    )
    latent_dim: int = field(
        default=2,
        metadata=knob(
            "--latent-dim",
            help="k, the VAE's latent dimension, 1-10 (2: the packaged VAE; others are trained once and cached)",
            check=check_latent_dim,
            later=True,
        ),
    )
    vae_per_arm: bool = field(
        default=False,
        metadata=knob("--vae-per-arm", help="a VAE with one latent block per arm (k even)", later=True),
    )

    def __post_init__(self) -> None:
        if self.vae_dir is not None and (not isinstance(self.vae_dir, str) or not self.vae_dir):
            raise ValueError(f"posture.vae_dir must be a folder name or null, got {self.vae_dir!r}")
        check_knobs(self, "posture")
        if self.dataset_n % 4:
            raise ValueError(f"posture.dataset_n must be a multiple of 4 and >= 24, got {self.dataset_n}")
        check_latent_dim(self.latent_dim, self.vae_per_arm)
        default_shape = self.latent_dim == 2 and not self.vae_per_arm
        if self.model == "identity" and (self.vae_dir is not None or not default_shape):
            raise ValueError(
                "the identity posture model has its own latent (the 8 moving joints, one block per arm); "
                "drop vae_dir, latent_dim and vae_per_arm, or use model 'vae'"
            )
        if self.vae_dir is not None and not default_shape:
            raise ValueError(
                "a VAE folder (vae_dir) brings its own latent dimension and arm blocks; drop latent_dim and vae_per_arm"
            )


SECTIONS: dict[str, type] = {
    "memory": MemoryConfig,
    "perception": PerceptionConfig,
    "body": BodyConfig,
    "phase1": Phase1Config,
    "phase2": Phase2Config,
    "posture": PostureConfig,
    "selfmodel": SelfModelConfig,
}
"""The sections of an :class:`ExperimentConfig`, by name."""
LATER_SECTIONS = ("selfmodel",)
"""Sections that joined after configs were first hashed: a file without one reads it at its defaults, and at its
defaults it is left out of every hash and name."""

FIELDS: dict[str, tuple[str, str]] = flat_fields(SECTIONS)
"""Flat name -> (section, field): the names presets, command-line options and version-1 files use (from each knob)."""
LATER_DEFAULTS: dict[str, dict[str, Any]] = later_defaults(SECTIONS)
"""Fields added after configs were first hashed (``knob(..., later=True)``), at their defaults (a clean scene is one too)."""


class Sectioned(Protocol):
    """What the file form and the identity of a config read of it (:class:`ExperimentConfig` is one).

    A protocol, so that :mod:`.files` and :mod:`.identity` need not import
    the class whose methods ask them.
    """

    @property
    def preset(self) -> str: ...
    @property
    def memory(self) -> MemoryConfig: ...
    @property
    def perception(self) -> PerceptionConfig: ...
    @property
    def body(self) -> BodyConfig: ...
    @property
    def phase1(self) -> Phase1Config: ...
    @property
    def phase2(self) -> Phase2Config: ...
    @property
    def posture(self) -> PostureConfig: ...
    @property
    def selfmodel(self) -> SelfModelConfig: ...

    def section_types(self) -> dict[str, type]:
        """The class of each section (those of :data:`SECTIONS`, or subclasses that add knobs)."""
        ...
