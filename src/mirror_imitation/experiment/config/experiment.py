"""The top of the config: :class:`ExperimentConfig`, its cross-section rules, presets and overrides.

:class:`ExperimentConfig` holds one section per component (see
:mod:`~mirror_imitation.experiment.config.sections`), checks the rules that
join sections when it is built, and makes a config from a preset and flat
overrides (:meth:`ExperimentConfig.from_preset`, :meth:`ExperimentConfig.override`).
Its file form is in :mod:`~mirror_imitation.experiment.config.files`, and
every name it gives an artifact in :mod:`~mirror_imitation.experiment.config.identity`;
its methods of those jobs ask them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

from mirror_imitation.experiment.config import files, identity
from mirror_imitation.experiment.config.phases import Phase1Config, Phase2Config
from mirror_imitation.experiment.config.sections import (
    SECTIONS,
    BodyConfig,
    MemoryConfig,
    PerceptionConfig,
    PostureConfig,
    SelfModelConfig,
)
from mirror_imitation.experiment.presets import PRESETS
from mirror_imitation.knobs import flat_fields
from mirror_imitation.perception.focus import parse_focus

if TYPE_CHECKING:
    from mirror_imitation.posture.babbling import BabblingConfig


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
    selfmodel: SelfModelConfig = field(default_factory=SelfModelConfig)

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
        warmup = parse_focus(self.perception.focus).candidates
        if warmup > self.phase1.max_frames:
            raise ValueError(
                f"the focus's warm-up of {warmup} frames is longer than the phase-1 stream (max_frames "
                f"{self.phase1.max_frames}); give the focus a shorter warmup= (or pool=) or raise max_frames"
            )
        train = self.posture.dataset_n - self.posture.dataset_n // 6
        if warmup > train:
            raise ValueError(
                f"the focus's warm-up of {warmup} frames is longer than the twin's warm-up stream (the {train} "
                "postures of the dataset's train split); give the focus a shorter warmup="
            )
        if self.uses_selfmodel:
            if not self.memory.per_arm:
                raise ValueError(
                    "the self-model's keys are per arm (one network per arm): add per_arm (--per-arm) or use --preset imitate"
                )
            if self.selfmodel.frames < self.memory.t:
                raise ValueError(
                    f"selfmodel.frames (--self-frames, the self-images) must be at least t ({self.memory.t}): the "
                    f"self-model learns from more frames than the memory keeps, got {self.selfmodel.frames}"
                )
        elif self.selfmodel.answer == "direct":
            raise ValueError(
                "--answer direct answers with a self-model's joints: give --encoder selfmodel:embed or selfmodel:joints"
            )
        if self.phase1.max_frames < self.memory.t:
            raise ValueError(
                f"max_frames (--max-frames, the phase-1 safety cap) must be >= t ({self.memory.t}), got {self.phase1.max_frames}"
            )

    @property
    def uses_selfmodel(self) -> bool:
        """Whether the keys come from a self-model (``--encoder selfmodel:...``), which is fitted before phase 1."""
        return self.perception.encoder.split(":", 1)[0] == "selfmodel"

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
        return files.config_to_dict(self)

    @classmethod
    def from_dict(cls, data: object) -> ExperimentConfig:
        """Rebuild a config from :meth:`to_dict` output, or from a flat version-1 ``config.json``."""
        return cls(**files.sections_from_dict(data))

    def check_files(self) -> None:
        """The checks that depend on this machine (:func:`~mirror_imitation.experiment.config.files.check_files`)."""
        files.check_files(self)

    def phase1_dict(self) -> dict[str, Any]:
        """The sections that decide phase 1 (:func:`~mirror_imitation.experiment.config.identity.phase1_dict`)."""
        return identity.phase1_dict(self)

    def config_hash(self) -> str:
        """A short hash of every setting (:func:`~mirror_imitation.experiment.config.identity.config_hash`)."""
        return identity.config_hash(self)

    def dataset_config(self) -> BabblingConfig:
        """The babbling dataset the held-out postures come from."""
        from mirror_imitation.posture.babbling import BabblingConfig

        p = self.posture
        return BabblingConfig(n=p.dataset_n, n_test=p.dataset_n // 6, seed=p.dataset_seed)
