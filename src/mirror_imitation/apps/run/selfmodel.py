"""A self-model that a batch run trained, kept in its folder and found again by the modes that do not train one.

A batch run keyed by a self-model (``--encoder selfmodel:embed|joints``, docs/selfmodel.md) keeps a copy of it
in its folder, ``selfmodel/`` (``right.onnx``, ``left.onnx`` and ``model.json`` as in the model cache, plus
``spec``: the hash of everything that decided the model), so the folder alone carries it when the cache is
cleared. The live mode and ``export`` do not train a self-model: :func:`find_selfmodel` reads the one a run
names (``--self-model RUN_DIR`` or ``MODEL_DIR``), else the config's own from the cache, and checks that it is
whole (its graphs match their checksums and run) and of this configuration (the same network settings and
resolution, and, when the spec is known, the same self-images). Each refusal is one line that says what to do.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mirror_imitation import fileio
from mirror_imitation.apps.run.folder import CONFIG_FILE
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import selfmodel_spec, spec_hash
from mirror_imitation.perception.selfmodel import MODEL_FILE, SelfModel, SelfModelEncoder
from mirror_imitation.perception.selfmodel_cache import read_model, save_model

log = logging.getLogger(__name__)

RUN_MODEL_DIR = "selfmodel"
"""The folder of a run's copy of its self-model."""
TRAIN_HINT = "mirror-imitation run --preset imitate-self --out runs/self"
"""The batch run that trains a self-model, for the error lines."""


@dataclass(frozen=True)
class FoundModel:
    """A self-model found for a config, and where it came from (for the log and ``metrics.json``)."""

    model: SelfModel
    source: str


def spec_of(config: ExperimentConfig) -> str:
    """The hash of everything that decides a config's self-model (its self-images and every network setting)."""
    return spec_hash(selfmodel_spec(config))


def keep_in_run(out: Path, model: SelfModel, config: ExperimentConfig) -> None:
    """Copy ``model`` into the run folder ``out`` (``selfmodel/``), with the spec of ``config`` that made it."""
    info = {**model.info, "spec": spec_of(config)}
    save_model(out / RUN_MODEL_DIR, SelfModel(model.graphs, model.resolution, model.embed, info))


def find_selfmodel(config: ExperimentConfig, named: str | Path | None, mode: str = "live") -> FoundModel:
    """The self-model ``config``'s keys come from: the one ``named`` (a batch run's folder or a model's folder),
    else the config's own from the model cache.

    Raises:
        ValueError: nothing is named and the cache holds none; the named one is missing, damaged or of another
            configuration (one line each, saying what to do).
    """
    if named is not None:
        return _named(config, Path(named))
    from mirror_imitation.experiment.selfimages import cached_selfmodel

    encoder = cached_selfmodel(config)
    if encoder is None or encoder.model is None:
        raise ValueError(
            f"the {mode} mode does not train a self-model, and the cache holds none for this configuration "
            f"({config.perception.encoder}); train one with the batch run ({TRAIN_HINT}, with this run's "
            "options) and name its folder with --self-model runs/self"
        )
    return FoundModel(encoder.model, "the model cache")


def run_encoder(folder: Path, config: ExperimentConfig) -> SelfModelEncoder | None:
    """The self-model key of the run in ``folder`` fitted with its own copy (``selfmodel/``), else with the
    config's model from the cache; ``None`` when neither is there (a damaged copy: one warning)."""
    from mirror_imitation.experiment.parts import build_encoder
    from mirror_imitation.experiment.selfimages import cached_selfmodel

    copy = folder / RUN_MODEL_DIR
    if (copy / MODEL_FILE).is_file():
        try:
            model = read_model(copy)
        except ValueError as err:
            log.warning("the run's copy of its self-model is damaged (%s); the model cache is read instead", err)
        else:
            encoder = build_encoder(config)
            if isinstance(encoder, SelfModelEncoder):
                encoder.fit(model)
                return encoder
    return cached_selfmodel(config)


def _named(config: ExperimentConfig, path: Path) -> FoundModel:
    """The self-model of a model folder or of a batch run's folder, checked against ``config``."""
    if (path / MODEL_FILE).is_file():
        model = _read(path, rerun=None)
        _check(config, model, path, model.info.get("spec"), None)
        return FoundModel(model, str(path))
    if not (path / CONFIG_FILE).is_file():
        raise ValueError(
            f"--self-model takes a batch run's folder (with {CONFIG_FILE}) or a self-model's folder (with "
            f"{MODEL_FILE}, right.onnx and left.onnx); {path} is neither"
        )
    run = _run_config(path)
    if not run.uses_selfmodel:
        raise ValueError(
            f"the run {path} has no self-model (its key is {run.perception.encoder}); name a run made with "
            f"--encoder selfmodel:embed or selfmodel:joints ({TRAIN_HINT})"
        )
    copy = path / RUN_MODEL_DIR
    if (copy / MODEL_FILE).is_file():
        model = _read(copy, rerun=path)
        _check(config, model, path, model.info.get("spec"), run)
        return FoundModel(model, str(copy))
    from mirror_imitation.experiment.selfimages import cached_selfmodel

    _check_settings(config, path, run.selfmodel.net_dict(), run.selfmodel.resolution)
    _check(config, None, path, spec_of(run), run)
    encoder = cached_selfmodel(run)
    if encoder is None or encoder.model is None:
        raise ValueError(
            f"the run {path} keeps no copy of its self-model (it was made before run folders kept one) and the "
            f"cache holds it no more (its self-images or model were removed); make it again with "
            f"mirror-imitation run --config {path / CONFIG_FILE} --out NEW and name NEW"
        )
    return FoundModel(encoder.model, f"the model cache (the self-model of {path})")


def _run_config(path: Path) -> ExperimentConfig:
    try:
        return ExperimentConfig.from_dict(fileio.read_json(path / CONFIG_FILE))
    except (OSError, ValueError, TypeError, KeyError) as err:
        raise ValueError(f"{path / CONFIG_FILE} is not a run's settings ({err})") from None


def _read(folder: Path, rerun: Path | None) -> SelfModel:
    """The whole model in ``folder``, its graphs run once; a damaged one is one line naming how to get it back."""
    try:
        return read_model(folder, check=True)
    except ValueError as err:
        again = (
            f"make it again with mirror-imitation run --config {rerun / CONFIG_FILE} --out NEW"
            if rerun is not None
            else f"copy it again, or train it with the batch run ({TRAIN_HINT})"
        )
        raise ValueError(f"the self-model is damaged: {err}; {again}") from None


def _check_settings(config: ExperimentConfig, path: Path, settings: Any, resolution: Any) -> None:
    """Refuse a model whose network settings or resolution are not ``config``'s (its keys would not be these)."""
    wanted = {**config.selfmodel.net_dict(), "resolution": config.selfmodel.resolution}
    given = {**(settings if isinstance(settings, dict) else {}), "resolution": resolution}
    differ = [k for k in wanted if given.get(k) != wanted[k]]
    if differ:
        shown = ", ".join(f"{_option('selfmodel', k)} {given.get(k)!r} (this run: {wanted[k]!r})" for k in differ)
        raise ValueError(
            f"the self-model of {path} was trained with other settings: {shown}; give this run the same options "
            "(a run's folder: --config RUN/config.json repeats them) or name a self-model trained with these"
        )


def _check(
    config: ExperimentConfig, model: SelfModel | None, path: Path, spec: Any, run: ExperimentConfig | None
) -> None:
    """Refuse a model of another configuration: other settings, or (when its spec is known) other self-images."""
    if model is not None:
        _check_settings(config, path, model.info.get("settings"), model.resolution)
    if spec is None or spec == spec_of(config):
        return
    what = "were babbled otherwise"
    if run is not None:
        differ = _differing_options(config, run)
        if differ:
            what = "come from other options: " + ", ".join(differ)
    raise ValueError(
        f"the self-model of {path} is of another configuration: its self-images {what}; give this run the run's "
        "options (--config RUN/config.json repeats them) or train a self-model for these"
    )


def _differing_options(config: ExperimentConfig, run: ExperimentConfig) -> list[str]:
    """The options of ``run`` that differ from ``config``'s and change its self-model, as ``--seed 1 (this run:
    0)``."""
    ours, theirs, flat = config.flat(), run.flat(), config.flat_names()
    out = []
    for name, value in ours.items():
        if theirs.get(name) == value:
            continue
        try:
            moved = spec_of(config.override({name: theirs.get(name)})) != spec_of(config)
        except (ValueError, TypeError):
            moved = True
        if moved:
            out.append(f"{_option(*flat[name])} {theirs.get(name)!r} (this run: {value!r})")
    return out


def _option(section: str, name: str) -> str:
    """The command-line option of a config field (``selfmodel``, ``width`` -> ``--self-width``)."""
    from dataclasses import fields

    from mirror_imitation.experiment.config.sections import SECTIONS
    from mirror_imitation.knobs import knob_of

    for f in fields(SECTIONS[section]):
        spec = knob_of(f)
        if f.name == name and spec is not None and spec.flag:
            return spec.flag
    return f"{section}.{name}"
