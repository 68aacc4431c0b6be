"""The config as a file: ``config.json`` (format version 2, nested), the flat files of version 1, and the files a run reads.

A config is written as ``config.json`` beside every result
(:func:`config_to_dict`); :func:`sections_from_dict` reads it back, and
also the flat files of format version 1 (:func:`migrate_v1`). Checks that
depend on the machine (does this model file exist?) run only in
:func:`check_files`, so a ``config.json`` written elsewhere loads and then
says what is missing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from mirror_imitation import __version__
from mirror_imitation.experiment.config.sections import FIELDS, LATER_SECTIONS, SECTIONS, Sectioned
from mirror_imitation.perception import check_encoder_spec
from mirror_imitation.sim.scene import Scene, parse_scene

FORMAT_VERSION = 2
"""Version of the ``config.json`` layout: 1 was flat, 2 is nested by component."""


def config_to_dict(config: Sectioned) -> dict[str, Any]:
    """The config as JSON-ready data, with the format and package versions for the record."""
    data: dict[str, Any] = {"format_version": FORMAT_VERSION, "preset": config.preset}
    for name in SECTIONS:
        data[name] = asdict(getattr(config, name))
    data["phase2"]["camera_offset"] = list(config.phase2.camera_offset)
    data["package_version"] = __version__
    return data


def sections_from_dict(data: object) -> dict[str, Any]:
    """The keywords of an ``ExperimentConfig`` (its preset and every section, built) from
    :func:`config_to_dict` output, or from a flat version-1 ``config.json``."""
    if not isinstance(data, Mapping):
        raise ValueError(f"a config is a JSON object of settings, got {type(data).__name__}")
    values = dict(data)
    values.pop("package_version", None)
    values.pop("provenance", None)  # written beside the settings (versions, model hashes), never hashed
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
            if name not in LATER_SECTIONS:
                missing.append(name)
            continue
        raw = values.get(name, {})
        if not isinstance(raw, Mapping):
            raise ValueError(f"config section {name!r} must be a JSON object, got {raw!r}")
        known = {f.name for f in fields(section)}
        extra = sorted(set(raw) - known)
        if extra:
            raise ValueError(f"unknown field(s) {extra} in config section {name!r}; fields: {', '.join(sorted(known))}")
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
    return built


def check_files(config: Sectioned) -> None:
    """The checks that depend on this machine: the files a run reads must exist and be readable.

    Raises:
        FileNotFoundError: the encoder's ONNX file, the postures file or the VAE folder is missing.
        ValueError: the postures file cannot be read.
    """
    name, arg = check_encoder_spec(config.perception.encoder, config.perception.pooling)
    if name == "onnx" and arg is not None and not Path(arg).is_file():
        raise FileNotFoundError(f"encoder file not found: {arg!r} (give onnx:PATH to an existing ONNX image backbone)")
    if config.phase2.postures_file is not None:
        from mirror_imitation.experiment.testsets import load_postures_file

        load_postures_file(config.phase2.postures_file)
    parse_scene(config.phase1.scene).check_files()
    parse_scene(config.phase2.scene).check_files()
    Scene(background=config.phase2.background).check_files()
    if config.posture.vae_dir is not None and not Path(config.posture.vae_dir).is_dir():
        raise FileNotFoundError(
            f"VAE folder not found: {config.posture.vae_dir} (make one with mirror-imitation train-vae --out DIR)"
        )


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
