"""The experiment's configuration: nested frozen dataclasses that validate themselves, one job a module.

:class:`ExperimentConfig` holds one section per component (memory,
perception, body, phase 1 at the mirror, phase 2 with the twin, the posture
model), each checking its own fields' types and ranges when it is built.
Each field is defined once, with its :func:`~mirror_imitation.knobs.knob`
metadata: its flat name (:data:`FIELDS`), its command-line flag and help
(the ``run``, ``live`` options are generated from them), its generic checks
and whether it joined after configs were first hashed (:data:`LATER_DEFAULTS`).

- :mod:`.sections` and :mod:`.phases`: the sections;
- :mod:`.experiment`: :class:`ExperimentConfig`, the rules that join
  sections, presets and overrides;
- :mod:`.files`: ``config.json`` (format version 2, nested; version 1 was
  flat and is migrated), and the checks of the files a run reads;
- :mod:`.identity`: every name of an artifact (the config hash, the phase-1
  identity, the key cache's recordings, a study's cache keys).

Every public name is importable from here. The presets (:data:`PRESETS`)
are in :mod:`mirror_imitation.experiment.presets`.
"""

from mirror_imitation.experiment.config.experiment import ExperimentConfig
from mirror_imitation.experiment.config.files import FORMAT_VERSION, migrate_v1
from mirror_imitation.experiment.config.identity import without_later_defaults
from mirror_imitation.experiment.config.phases import SPLITS, TWIN_SHOWS, Phase1Config, Phase2Config
from mirror_imitation.experiment.config.sections import (
    CALIBRATIONS,
    FIELDS,
    LATER_DEFAULTS,
    LATER_SECTIONS,
    MAX_T,
    SECTIONS,
    BodyConfig,
    MemoryConfig,
    PerceptionConfig,
    PostureConfig,
    SelfModelConfig,
    parse_d,
)
from mirror_imitation.experiment.presets import PRESETS
from mirror_imitation.knobs import knob

__all__ = [
    "CALIBRATIONS",
    "FIELDS",
    "FORMAT_VERSION",
    "LATER_DEFAULTS",
    "LATER_SECTIONS",
    "MAX_T",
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
    "SelfModelConfig",
    "knob",
    "migrate_v1",
    "parse_d",
    "without_later_defaults",
]
