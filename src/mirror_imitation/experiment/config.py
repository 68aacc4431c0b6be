"""The experiment's configuration: nested frozen dataclasses that validate themselves.

:class:`ExperimentConfig` holds one section per component (memory,
perception, body, phase 1 at the mirror, phase 2 with the twin, the posture
model), each checking its own fields' types and ranges when it is built.
Each field is defined once, with its :func:`~mirror_imitation.experiment.knobs.knob`
metadata: its flat name (:data:`FIELDS`), its command-line flag and help
(the ``run``, ``live`` options are generated from them), its generic checks
and whether it joined after configs were first hashed (:data:`LATER_DEFAULTS`).
Checks that depend on the machine (does this model file exist?) run only in
:meth:`ExperimentConfig.check_files`, so a ``config.json`` written elsewhere
loads and then says what is missing. The encoder, pooling, rule and body
names are checked against their registries, never against a list kept here.

A config is written as ``config.json`` beside every result (format version
2, nested); :meth:`ExperimentConfig.from_dict` also reads the flat files of
format version 1. The presets (:data:`PRESETS`) are in
:mod:`mirror_imitation.experiment.presets`.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mirror_imitation import __version__
from mirror_imitation.core.memory import resolve_scale
from mirror_imitation.core.rules import RULES
from mirror_imitation.experiment.goals import GOAL_KINDS, PATHS
from mirror_imitation.experiment.knobs import check_knobs, flat_fields, knob, later_defaults, parse_floats3
from mirror_imitation.experiment.presets import PRESETS
from mirror_imitation.perception import check_encoder_spec
from mirror_imitation.perception.focus import canonical_focus, parse_focus
from mirror_imitation.posture.codec import check_latent_dim
from mirror_imitation.posture.models import POSTURE_MODELS
from mirror_imitation.sim import BODIES
from mirror_imitation.sim.appearance import parse_color
from mirror_imitation.sim.backdrop import background_kind
from mirror_imitation.sim.motion import check_step
from mirror_imitation.sim.scene import TWIN_BACKGROUND, TWIN_COLOR, Scene, check_scene_spec, parse_scene

if TYPE_CHECKING:
    from mirror_imitation.posture.babbling import BabblingConfig

__all__ = [
    "CALIBRATIONS",
    "FIELDS",
    "FORMAT_VERSION",
    "LATER_DEFAULTS",
    "PRESETS",
    "SECTIONS",
    "SPLITS",
    "TWIN_SHOWS",
    "BodyConfig",
    "ExperimentConfig",
    "MemoryConfig",
    "PerceptionConfig",
    "Phase1Config",
    "Phase2Config",
    "PostureConfig",
    "knob",
    "migrate_v1",
    "parse_d",
    "without_later_defaults",
]

FORMAT_VERSION = 2
"""Version of the ``config.json`` layout: 1 was flat, 2 is nested by component."""

SPLITS = ("test", "validation")
CALIBRATIONS = ("none", "frames", "loo")
TWIN_SHOWS = ("projected", "raw")
MAX_T = 100_000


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
        default="cls", metadata=knob("--pooling", help="ViT pooling: cls, mean, grid:G, cls+mean", metavar="P")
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
class Phase1Config:
    """Babbling at the mirror.

    ``seed`` draws the movements; ``step_deg`` is the joint step per frame;
    ``path`` moves straight in joint space or in latent space between goals
    G(z), z uniform in [-r, r]^2 with r = ``latent_range``; ``max_frames``
    caps the frames; ``mirror`` flips the view as a real mirror does;
    ``present_test`` shows the showcase postures first; ``scene`` is the
    scene at the mirror (a spec of :func:`~mirror_imitation.sim.scene.parse_scene`).
    ``goals`` says where the movements go: to G(z) for z uniform in the
    latent box (``latent``, the paper's), or to postures of the babbling
    dataset's train split (``postures``: the robot's own motor repertoire,
    disjoint from the held-out postures), or to the one of ``cover_candidates``
    such postures farthest from the goals visited so far (``cover``: the
    babbling spreads over the repertoire). ``flip`` also offers each frame's
    left-right flip paired with the mirror posture (the body is symmetric;
    see :mod:`~mirror_imitation.experiment.frames`).
    """

    seed: int = field(default=0, metadata=knob("--seed", help="babbling seed of phase 1", minimum=0))
    step_deg: float = field(
        default=3.0, metadata=knob("--step-deg", help="joint step per frame while babbling", check=check_step)
    )
    path: str = field(
        default="joint",
        metadata=knob(
            "--path", help="babbling moves in a straight line in joint space or in latent space", choices=PATHS
        ),
    )
    latent_range: float = field(
        default=1.0,
        metadata=knob(
            "--latent-range",
            help="babbling goals G(z) with z uniform in [-r, r]^2",
            positive=True,
        ),
    )
    max_frames: int = field(default=5000, metadata=knob("--max-frames", help="safety cap on phase-1 frames", minimum=1))
    mirror: bool = field(
        default=True, metadata=knob("--no-mirror", help="phase 1 sees an unflipped front view", name="mirror")
    )
    present_test: bool = field(
        default=False, metadata=knob("--present-test", help="present the showcase postures in phase 1 first")
    )
    scene: str = field(
        default="clean",
        metadata=knob("--scene", help="phase 1's scene: clean, room, outdoor, ... [:key=value,...]", metavar="SPEC"),
    )
    goals: str = field(
        default="latent",
        metadata=knob(
            "--goals",
            help="babbling goes to G(z), z in the latent box (the paper's), to postures of the dataset's train "
            "split, or (cover) to the one of --cover-candidates such postures farthest from the goals visited so far",
            choices=GOAL_KINDS,
            later=True,
        ),
    )
    flip: bool = field(
        default=False,
        metadata=knob(
            "--flip",
            help="phase 1 also offers each frame flipped left-right with the arms swapped (the body is symmetric)",
            later=True,
        ),
    )
    cover_candidates: int = field(
        default=16,
        metadata=knob("--cover-candidates", help="with --goals cover: candidates per goal", minimum=2, later=True),
    )

    def __post_init__(self) -> None:
        check_scene_spec(self.scene, "phase1.scene (--scene)")
        check_knobs(self, "phase1")


@dataclass(frozen=True)
class Phase2Config:
    """The twin: its ``color``, ``background`` and the view of it (``camera_offset``, metres), and
    the postures it shows: ``n_test`` of the babbling test split drawn with ``test_seed`` from
    ``split``, or the user's ``postures_file``; ``scene`` is the twin's scene (a spec of
    :func:`~mirror_imitation.sim.scene.parse_scene`). A ``color`` or ``background`` other than
    the default (red, white) wins over the scene's; ``camera_offset`` adds to the scene's jitter.
    ``twin_shows`` says whether the twin takes a held-out posture x as it is (``raw``) or its
    projection G(H(x)) onto the posture model (``projected``, the paper's protocol: its twin's
    postures came from the VAE's decoder)."""

    color: str = field(
        default=TWIN_COLOR,
        metadata=knob("--color", help="the twin's cover colour: red, blue, ..., '#rrggbb'", metavar="C"),
    )
    background: str = field(
        default=TWIN_BACKGROUND,
        metadata=knob("--background", help="the twin's background colour (wins over --twin-scene's)", metavar="C"),
    )
    camera_offset: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0),
        metadata=knob(
            "--camera-offset", help="shift of the view of the twin, x,y,z metres", parse=parse_floats3, metavar="X,Y,Z"
        ),
    )
    test_seed: int = field(
        default=0, metadata=knob("--test-seed", help="seed that draws the held-out postures", minimum=0)
    )
    n_test: int = field(default=100, metadata=knob("--n-test", help="number of held-out postures", minimum=1))
    split: str = field(
        default="test", metadata=knob("--split", help="draw held-out postures from test or validation", choices=SPLITS)
    )
    postures_file: str | None = field(
        default=None,
        metadata=knob(
            "--postures", help="JSON list of 10-angle postures for the twin", unset="held-out postures", metavar="FILE"
        ),
    )
    scene: str = field(
        default="clean",
        metadata=knob(
            "--twin-scene",
            help="the twin's scene, e.g. room:background=brick,light=0.6,noise=0.02",
            name="twin_scene",
            metavar="SPEC",
        ),
    )
    twin_shows: str = field(
        default="projected",
        metadata=knob(
            "--twin-shows",
            help="the twin takes a held-out posture x projected onto the posture model (G(H(x)), the paper's) or raw x",
            choices=TWIN_SHOWS,
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "phase2")
        check_scene_spec(self.scene, "phase2.scene (--twin-scene)")
        if not isinstance(self.color, str):
            raise ValueError(f"phase2.color must be a colour name, '#rrggbb' or 'r,g,b', got {self.color!r}")
        parse_color(self.color)
        if not isinstance(self.background, str):
            raise ValueError(
                f"phase2.background must be a colour, a photo name or an image file, got {self.background!r}"
            )
        background_kind(self.background)
        offset = self.camera_offset
        if isinstance(offset, (str, bytes)) or not hasattr(offset, "__len__") or len(offset) != 3:
            raise ValueError(f"phase2.camera_offset must be 3 numbers x,y,z in metres, got {offset!r}")
        numbers = [v for v in offset if not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)]
        if len(numbers) != 3:
            raise ValueError(f"phase2.camera_offset must be 3 finite numbers x,y,z in metres, got {offset!r}")
        object.__setattr__(self, "camera_offset", tuple(float(v) for v in numbers))
        if self.postures_file is not None and (not isinstance(self.postures_file, str) or not self.postures_file):
            raise ValueError(f"phase2.postures_file must be a file name or null, got {self.postures_file!r}")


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

    def dataset_config(self) -> BabblingConfig:
        """The babbling dataset the held-out postures come from."""
        from mirror_imitation.posture.babbling import BabblingConfig

        return BabblingConfig(n=self.dataset_n, n_test=self.dataset_n // 6, seed=self.dataset_seed)


SECTIONS: dict[str, type] = {
    "memory": MemoryConfig,
    "perception": PerceptionConfig,
    "body": BodyConfig,
    "phase1": Phase1Config,
    "phase2": Phase2Config,
    "posture": PostureConfig,
}
"""The sections of an :class:`ExperimentConfig`, by name."""

FIELDS: dict[str, tuple[str, str]] = flat_fields(SECTIONS)
"""Flat name -> (section, field): the names presets, command-line options and version-1 files use (from each knob)."""


@dataclass(frozen=True)
class ExperimentConfig:
    """Every knob of one run of the experiment, one section per component."""

    preset: str = "paper"
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    phase1: Phase1Config = field(default_factory=Phase1Config)
    phase2: Phase2Config = field(default_factory=Phase2Config)
    posture: PostureConfig = field(default_factory=PostureConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.preset, str) or self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; presets: {', '.join(PRESETS)}")
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"config section {name!r} must be a {cls.__name__}, got {getattr(self, name)!r}")
        if (
            self.memory.per_arm
            and self.posture.model == "vae"
            and self.posture.vae_dir is None
            and not self.posture.vae_per_arm
        ):
            raise ValueError(
                "an association per arm (per_arm) needs a posture model with one block per arm: "
                "add vae_per_arm (--vae-per-arm), use posture_model identity, or a per-arm vae_dir"
            )
        warmup = parse_focus(self.perception.focus).warmup
        if warmup > self.phase1.max_frames:
            raise ValueError(
                f"the focus's warm-up of {warmup} frames is longer than the phase-1 stream (max_frames "
                f"{self.phase1.max_frames}); give the focus a shorter warmup= or raise max_frames"
            )
        train = self.posture.dataset_n - self.posture.dataset_n // 6
        if warmup > train:
            raise ValueError(
                f"the focus's warm-up of {warmup} frames is longer than the twin's warm-up stream (the {train} "
                "postures of the dataset's train split); give the focus a shorter warmup="
            )
        if self.phase1.max_frames < self.memory.t:
            raise ValueError(
                f"max_frames (--max-frames, the phase-1 safety cap) must be >= t ({self.memory.t}), got {self.phase1.max_frames}"
            )

    @classmethod
    def from_preset(cls, preset: str = "paper", **overrides: Any) -> ExperimentConfig:
        """The preset's settings with ``overrides`` (flat names, those not None) applied on top."""
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
        values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
        return cls(preset=preset).override(values)

    def override(self, changes: Mapping[str, Any]) -> ExperimentConfig:
        """A copy with ``changes`` applied: keys are flat aliases (``t``) or ``section.field`` (``memory.t``)."""
        flat = self.flat_names()
        grouped: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for key, value in changes.items():
            if key == "preset":
                top["preset"] = value
                continue
            if "." in key:
                section, name = key.split(".", 1)
            else:
                section, name = flat.get(key, ("", key))
            if section not in SECTIONS or name not in {f.name for f in fields(getattr(self, section))}:
                raise ValueError(f"unknown config field {key!r}; fields: {', '.join(sorted(flat))} (or section.field)")
            grouped.setdefault(section, {})[name] = value
        sections = {name: replace(getattr(self, name), **vals) for name, vals in grouped.items()}
        return replace(self, **top, **sections)

    def section_types(self) -> dict[str, type]:
        """The class of each section of this config: those of :data:`SECTIONS`, or subclasses that add knobs."""
        return {name: type(getattr(self, name)) for name in SECTIONS}

    def flat_names(self) -> dict[str, tuple[str, str]]:
        """Flat name -> (section, field) of this config's sections: :data:`FIELDS`, or more for extended sections."""
        return flat_fields(self.section_types())

    def flat(self) -> dict[str, Any]:
        """Every field under its flat alias (``t``, ``encoder``, ...), for tables and summaries."""
        return {alias: getattr(getattr(self, section), name) for alias, (section, name) in self.flat_names().items()}

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON-ready data, with the format and package versions for the record."""
        data: dict[str, Any] = {"format_version": FORMAT_VERSION, "preset": self.preset}
        for name in SECTIONS:
            data[name] = asdict(getattr(self, name))
        data["phase2"]["camera_offset"] = list(self.phase2.camera_offset)
        data["package_version"] = __version__
        return data

    @classmethod
    def from_dict(cls, data: object) -> ExperimentConfig:
        """Rebuild a config from :meth:`to_dict` output, or from a flat version-1 ``config.json``."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a config is a JSON object of settings, got {type(data).__name__}")
        values = dict(data)
        values.pop("package_version", None)
        version = values.pop("format_version", 1)
        if version == 1:
            values = migrate_v1(values)
        elif version != FORMAT_VERSION:
            raise ValueError(
                f"config format_version {version!r} is not known to this package (it reads 1 and {FORMAT_VERSION})"
            )
        unknown = sorted(set(values) - {"preset", *SECTIONS})
        if unknown:
            raise ValueError(f"unknown config section(s) {unknown}; sections: preset, {', '.join(SECTIONS)}")
        built: dict[str, Any] = {"preset": values.get("preset", "paper")}
        missing = [] if version == 1 or "preset" in values else ["preset"]
        for name, section in SECTIONS.items():
            if name not in values and version != 1:
                missing.append(name)
                continue
            raw = values.get(name, {})
            if not isinstance(raw, Mapping):
                raise ValueError(f"config section {name!r} must be a JSON object, got {raw!r}")
            known = {f.name for f in fields(section)}
            extra = sorted(set(raw) - known)
            if extra:
                raise ValueError(
                    f"unknown field(s) {extra} in config section {name!r}; fields: {', '.join(sorted(known))}"
                )
            items = dict(raw)
            if name == "phase2" and isinstance(items.get("camera_offset"), list):
                items["camera_offset"] = tuple(items["camera_offset"])
            built[name] = section(**items)
        if missing:
            raise ValueError(
                f"the config lacks {', '.join(missing)}: a config of format version {FORMAT_VERSION} holds the preset "
                f"and every section ({', '.join(SECTIONS)}); restore {'it' if len(missing) == 1 else 'them'} "
                "(no defaults are taken in their place)"
            )
        return cls(**built)

    def check_files(self) -> None:
        """The checks that depend on this machine: the files a run reads must exist and be readable.

        Raises:
            FileNotFoundError: the encoder's ONNX file, the postures file or the VAE folder is missing.
            ValueError: the postures file cannot be read.
        """
        name, arg = check_encoder_spec(self.perception.encoder, self.perception.pooling)
        if name == "onnx" and arg is not None and not Path(arg).is_file():
            raise FileNotFoundError(
                f"encoder file not found: {arg!r} (give onnx:PATH to an existing ONNX image backbone)"
            )
        if self.phase2.postures_file is not None:
            from mirror_imitation.experiment.testsets import load_postures_file

            load_postures_file(self.phase2.postures_file)
        parse_scene(self.phase1.scene).check_files()
        parse_scene(self.phase2.scene).check_files()
        Scene(background=self.phase2.background).check_files()
        if self.posture.vae_dir is not None and not Path(self.posture.vae_dir).is_dir():
            raise FileNotFoundError(
                f"VAE folder not found: {self.posture.vae_dir} (make one with mirror-imitation train-vae --out DIR)"
            )

    def phase1_dict(self) -> dict[str, Any]:
        """The sections that decide phase 1 (its memory and frames); phase 2 may change without them.

        Later knobs at their defaults and a clean scene are left out, as in :meth:`config_hash`.
        """
        data = without_later_defaults(self.to_dict(), later_defaults(self.section_types()))
        data["body"].pop("twin", None)  # the twin's body is seen in phase 2 only
        return {name: data[name] for name in ("memory", "perception", "body", "phase1", "posture")}

    def config_hash(self) -> str:
        """A short hash of every setting (not the package version): names the run in tables.

        Later knobs at their defaults and a clean scene are left out, so older configs keep their hash.
        """
        data = {k: v for k, v in self.to_dict().items() if k != "package_version"}
        data = without_later_defaults(data, later_defaults(self.section_types()))
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]

    def dataset_config(self) -> BabblingConfig:
        """The babbling dataset the held-out postures come from."""
        return self.posture.dataset_config()


LATER_DEFAULTS: dict[str, dict[str, Any]] = later_defaults(SECTIONS)
"""Fields added after configs were first hashed (``knob(..., later=True)``), at their defaults (a clean scene is one too)."""


def without_later_defaults(
    data: dict[str, Any], later: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """``to_dict`` data without the fields added later that keep their defaults, and without clean scenes.

    So a config that uses none of the later knobs keeps the hash (and the
    study recordings keep the names) it had before those knobs existed.
    ``later`` is section -> {field: default} (default :data:`LATER_DEFAULTS`).
    """
    for section, defaults in (LATER_DEFAULTS if later is None else later).items():
        if section in data:
            data[section] = {k: v for k, v in data[section].items() if defaults.get(k, object()) != v}
    for section in ("phase1", "phase2"):
        if section in data and "scene" in data[section] and parse_scene(data[section]["scene"]).is_clean:
            del data[section]["scene"]
    return data


def migrate_v1(flat: Mapping[str, Any]) -> dict[str, Any]:
    """A flat version-1 ``config.json`` (every field at the top level) as nested version-2 data."""
    nested: dict[str, Any] = {name: {} for name in SECTIONS}
    out: dict[str, Any] = {}
    for key, value in flat.items():
        if key == "preset":
            out["preset"] = value
        elif key in FIELDS:
            section, name = FIELDS[key]
            nested[section][name] = value
        else:
            raise ValueError(f"unknown config field {key!r} in a version-1 config; fields: {', '.join(sorted(FIELDS))}")
    return {**out, **nested}
