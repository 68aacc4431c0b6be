"""The experiment's configuration: nested frozen dataclasses that validate themselves, and the presets.

:class:`ExperimentConfig` holds one section per component (memory,
perception, body, phase 1 at the mirror, phase 2 with the twin, the posture
model), each checking its own fields' types and ranges when it is built.
Checks that depend on the machine (does this model file exist?) run only in
:meth:`ExperimentConfig.check_files`, so a ``config.json`` written elsewhere
loads and then says what is missing. The encoder, pooling, rule and body
names are checked against their registries, never against a list kept here.

A config is written as ``config.json`` beside every result (format version
2, nested); :meth:`ExperimentConfig.from_dict` also reads the flat files of
format version 1. Presets name tested settings in flat field names (the
aliases of :data:`FIELDS`): ``paper`` is the paper's; ``best`` and
``best-vit`` are the best settings found on the validation postures;
``best-vit-int8`` is ``best-vit`` with the int8 ViT (its NMAE cost against
fp32, +0.16 points over 3 seeds, is in ``benchmarks/results/int8_accuracy.json``);
``imitate`` imitates the twin's actual posture (the twin takes raw held-out
postures): the joint angles themselves as values, one association per arm,
babbling in 20-degree steps towards postures of the robot's own motor
repertoire, each the farthest of 8 candidates from the goals so far (chosen
on the validation split by ``studies/tune-imitate.toml``; there the tuned
d = 0.02 beat the robot's own choice of d, ``calibrate = "frames"``); ``imitate-vit`` is the same with
the DINOv2 grid:4 features.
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
from mirror_imitation.perception import check_encoder_spec
from mirror_imitation.posture.codec import CODECS, check_latent_dim
from mirror_imitation.sim import BODIES
from mirror_imitation.sim.motion import check_step
from mirror_imitation.sim.scene import parse_color
from mirror_imitation.sim.scenes import Scene, background_kind, check_scene_spec, parse_scene

if TYPE_CHECKING:
    from mirror_imitation.posture.babbling import BabblingConfig

FORMAT_VERSION = 2
"""Version of the ``config.json`` layout: 1 was flat, 2 is nested by component."""

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"t": 100, "d": "sqrt", "eps": 0.2, "rule": "dot", "encoder": "dinov2-vits14", "pooling": "cls"},
    "best": {
        "t": 100,
        "d": 0.02,
        "eps": 0.12,
        "rule": "cosine",
        "encoder": "pixels:32",
        "pooling": "cls",
        "path": "latent",
    },
    "best-vit": {"t": 100, "d": 0.05, "eps": 0.2, "rule": "cosine", "encoder": "dinov2-vits14", "pooling": "grid:4"},
    "best-vit-int8": {
        "t": 100,
        "d": 0.05,
        "eps": 0.2,
        "rule": "cosine",
        "encoder": "dinov2-vits14-int8",
        "pooling": "grid:4",
    },
}
"""Named settings (flat field names); explicit options override them."""

_IMITATE: dict[str, Any] = {
    "t": 200,
    "d": 0.02,
    "eps": 0.4,
    "rule": "cosine",
    "encoder": "pixels:32",
    "pooling": "cls",
    "path": "joint",
    "step_deg": 20.0,
    "goals": "cover",
    "cover_candidates": 8,
    "posture_model": "identity",
    "per_arm": True,
    "twin_shows": "raw",
}
PRESETS["imitate"] = _IMITATE
PRESETS["imitate-vit"] = {**_IMITATE, "encoder": "dinov2-vits14", "pooling": "grid:4"}
PRESETS["best-vit-block6"] = {**PRESETS["best-vit"], "encoder": "dinov2-vits14:6"}

SPLITS = ("test", "validation")
CALIBRATIONS = ("none", "frames", "loo")
TWIN_SHOWS = ("projected", "raw")
MAX_T = 100_000


def _int(section: str, name: str, value: object, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{section}.{name} must be a whole number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{section}.{name} must be >= {minimum}, got {value!r}")
    return int(value)


def _number(section: str, name: str, value: object, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{section}.{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{section}.{name} must be > 0, got {value!r}")
    if value < 0:
        raise ValueError(f"{section}.{name} must be >= 0, got {value!r}")
    return float(value)


def _bool(section: str, name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{section}.{name} must be true or false, got {value!r}")
    return value


def _choice(section: str, name: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{section}.{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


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

    t: int = 100
    d: float | str = "sqrt"
    eps: float = 0.2
    rule: str = "dot"
    d_phase1: float | str | None = None
    per_arm: bool = False
    calibrate: str = "none"

    def __post_init__(self) -> None:
        t = _int("memory", "t", self.t, 1)
        if t > MAX_T:
            raise ValueError(f"memory.t (--t, the pairs to collect) must be at most {MAX_T}, got {t}")
        object.__setattr__(self, "d", parse_d(self.d))
        if self.d_phase1 is not None:
            object.__setattr__(self, "d_phase1", parse_d(self.d_phase1))
        object.__setattr__(self, "eps", _number("memory", "eps", self.eps))
        if not isinstance(self.rule, str) or self.rule not in RULES:
            raise ValueError(f"unknown association rule {self.rule!r}; rules: {', '.join(RULES.names())}")
        _bool("memory", "per_arm", self.per_arm)
        _choice("memory", "calibrate", self.calibrate, CALIBRATIONS)


@dataclass(frozen=True)
class PerceptionConfig:
    """The image encoder F: a registered ``encoder`` spec and its ``pooling``."""

    encoder: str = "dinov2-vits14"
    pooling: str = "cls"

    def __post_init__(self) -> None:
        check_encoder_spec(self.encoder, self.pooling)


@dataclass(frozen=True)
class BodyConfig:
    """The body backend (a name in :data:`mirror_imitation.sim.BODIES`) of both robots."""

    backend: str = "pybullet-icub"

    def __post_init__(self) -> None:
        if not isinstance(self.backend, str) or self.backend not in BODIES:
            raise ValueError(f"unknown body backend {self.backend!r}; backends: {', '.join(BODIES.names())}")


@dataclass(frozen=True)
class Phase1Config:
    """Babbling at the mirror.

    ``seed`` draws the movements; ``step_deg`` is the joint step per frame;
    ``path`` moves straight in joint space or in latent space between goals
    G(z), z uniform in [-r, r]^2 with r = ``latent_range``; ``max_frames``
    caps the frames; ``mirror`` flips the view as a real mirror does;
    ``present_test`` shows the showcase postures first; ``scene`` is the
    scene at the mirror (a spec of :func:`~mirror_imitation.sim.scenes.parse_scene`).
    ``goals`` says where the movements go: to G(z) for z uniform in the
    latent box (``latent``, the paper's), or to postures of the babbling
    dataset's train split (``postures``: the robot's own motor repertoire,
    disjoint from the held-out postures), or to the one of ``cover_candidates``
    such postures farthest from the goals visited so far (``cover``: the
    babbling spreads over the repertoire). ``flip`` also offers each frame's
    left-right flip paired with the mirror posture (the body is symmetric;
    see :mod:`~mirror_imitation.experiment.frames`).
    """

    seed: int = 0
    step_deg: float = 3.0
    path: str = "joint"
    latent_range: float = 1.0
    max_frames: int = 5000
    mirror: bool = True
    present_test: bool = False
    scene: str = "clean"
    goals: str = "latent"
    flip: bool = False
    cover_candidates: int = 16

    def __post_init__(self) -> None:
        check_scene_spec(self.scene, "phase1.scene (--scene)")
        _int("phase1", "seed", self.seed)
        _choice("phase1", "goals", self.goals, GOAL_KINDS)
        _bool("phase1", "flip", self.flip)
        _int("phase1", "cover_candidates", self.cover_candidates, 2)
        object.__setattr__(self, "step_deg", check_step(self.step_deg))
        _choice("phase1", "path", self.path, PATHS)
        object.__setattr__(self, "latent_range", _number("phase1", "latent_range", self.latent_range, positive=True))
        _int("phase1", "max_frames", self.max_frames, 1)
        _bool("phase1", "mirror", self.mirror)
        _bool("phase1", "present_test", self.present_test)


@dataclass(frozen=True)
class Phase2Config:
    """The twin: its ``color``, ``background`` and the view of it (``camera_offset``, metres), and
    the postures it shows: ``n_test`` of the babbling test split drawn with ``test_seed`` from
    ``split``, or the user's ``postures_file``; ``scene`` is the twin's scene (a spec of
    :func:`~mirror_imitation.sim.scenes.parse_scene`). A ``color`` or ``background`` other than
    the default (red, white) wins over the scene's; ``camera_offset`` adds to the scene's jitter.
    ``twin_shows`` says whether the twin takes a held-out posture x as it is (``raw``) or its
    projection G(H(x)) onto the posture model (``projected``, the paper's protocol: its twin's
    postures came from the VAE's decoder)."""

    color: str = "red"
    background: str = "white"
    camera_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    test_seed: int = 0
    n_test: int = 100
    split: str = "test"
    postures_file: str | None = None
    scene: str = "clean"
    twin_shows: str = "projected"

    def __post_init__(self) -> None:
        _choice("phase2", "twin_shows", self.twin_shows, TWIN_SHOWS)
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
        _int("phase2", "test_seed", self.test_seed)
        _int("phase2", "n_test", self.n_test, 1)
        _choice("phase2", "split", self.split, SPLITS)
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

    vae_dir: str | None = None
    dataset_seed: int = 0
    dataset_n: int = 60_000
    model: str = "vae"
    latent_dim: int = 2
    vae_per_arm: bool = False

    def __post_init__(self) -> None:
        if self.vae_dir is not None and (not isinstance(self.vae_dir, str) or not self.vae_dir):
            raise ValueError(f"posture.vae_dir must be a folder name or null, got {self.vae_dir!r}")
        _int("posture", "dataset_seed", self.dataset_seed)
        n = _int("posture", "dataset_n", self.dataset_n, 24)
        if n % 4:
            raise ValueError(f"posture.dataset_n must be a multiple of 4 and >= 24, got {n}")
        _choice("posture", "model", self.model, CODECS)
        _bool("posture", "vae_per_arm", self.vae_per_arm)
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

FIELDS: dict[str, tuple[str, str]] = {
    f.name: (section, f.name) for section, cls in SECTIONS.items() for f in fields(cls)
}
"""Flat alias -> (section, field): the names presets, command-line options and version-1 files use."""
FIELDS["body"] = FIELDS.pop("backend")
FIELDS["posture_model"] = FIELDS.pop("model")
FIELDS["scene"] = ("phase1", "scene")
FIELDS["twin_scene"] = ("phase2", "scene")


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
        grouped: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for key, value in changes.items():
            if key == "preset":
                top["preset"] = value
                continue
            if "." in key:
                section, name = key.split(".", 1)
            else:
                section, name = FIELDS.get(key, ("", key))
            if section not in SECTIONS or name not in {f.name for f in fields(SECTIONS[section])}:
                raise ValueError(
                    f"unknown config field {key!r}; fields: {', '.join(sorted(FIELDS))} (or section.field)"
                )
            grouped.setdefault(section, {})[name] = value
        sections = {name: replace(getattr(self, name), **vals) for name, vals in grouped.items()}
        return replace(self, **top, **sections)

    def flat(self) -> dict[str, Any]:
        """Every field under its flat alias (``t``, ``encoder``, ...), for tables and summaries."""
        return {alias: getattr(getattr(self, section), name) for alias, (section, name) in FIELDS.items()}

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
        for name, section in SECTIONS.items():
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
        data = without_later_defaults(self.to_dict())
        return {name: data[name] for name in ("memory", "perception", "body", "phase1", "posture")}

    def config_hash(self) -> str:
        """A short hash of every setting (not the package version): names the run in tables.

        Later knobs at their defaults and a clean scene are left out, so older configs keep their hash.
        """
        data = without_later_defaults({k: v for k, v in self.to_dict().items() if k != "package_version"})
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]

    def dataset_config(self) -> BabblingConfig:
        """The babbling dataset the held-out postures come from."""
        return self.posture.dataset_config()


LATER_DEFAULTS: dict[str, dict[str, Any]] = {
    "memory": {"d_phase1": None, "per_arm": False, "calibrate": "none"},
    "phase1": {"goals": "latent", "flip": False, "cover_candidates": 16},
    "phase2": {"twin_shows": "projected"},
    "posture": {"model": "vae", "latent_dim": 2, "vae_per_arm": False},
}
"""Fields added after configs were first hashed, at their defaults (a clean scene is one too)."""


def without_later_defaults(data: dict[str, Any]) -> dict[str, Any]:
    """``to_dict`` data without the fields added later that keep their defaults, and without clean scenes.

    So a config that uses none of the later knobs keeps the hash (and the
    study recordings keep the names) it had before those knobs existed.
    """
    for section, defaults in LATER_DEFAULTS.items():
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
