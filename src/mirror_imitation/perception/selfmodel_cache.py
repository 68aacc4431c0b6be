"""The self-model's cache: where a model is named and kept, how it is read back and checked, trained when
missing (:func:`load_or_train`), and what a run reports of it.

A model is named by the SHA-256 of its self-images' content and every
training setting (:func:`model_key`) and its folder holds ``right.onnx``,
``left.onnx`` and ``model.json`` (the checksum of each graph, the training
curves and errors). A graph whose checksum does not match is named in one
warning and trained again; a cached model runs without torch. The model
itself and its encoder are in :mod:`~mirror_imitation.perception.selfmodel`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import __version__, fileio
from mirror_imitation.perception.selfmodel import (
    ARM_FILES,
    MODEL_FILE,
    MODEL_FORMAT,
    RUN_THREADS,
    SelfData,
    SelfModel,
)
from mirror_imitation.perception.selfnet import ARM_DOF, NetSettings, onnx_model, session

log = logging.getLogger(__name__)


def model_key(checksum: str, settings: NetSettings, resolution: int) -> str:
    """The cache name of the self-model trained on self-images of ``checksum`` with ``settings``."""
    data = {
        "format": MODEL_FORMAT,
        "package": __version__,
        "data": checksum,
        "resolution": resolution,
        **settings.net_dict(),
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def model_dir(checksum: str, settings: NetSettings, resolution: int) -> Path:
    """Where that self-model lives in the cache."""
    return fileio.cache_dir() / "selfmodel" / model_key(checksum, settings, resolution)


def read_model(folder: Path, *, check: bool = False) -> SelfModel:
    """The self-model in ``folder``, whole: each graph matches its SHA-256 in ``model.json``; with ``check`` both
    graphs also load in onnxruntime and give the shapes ``model.json`` declares.

    Raises:
        FileNotFoundError: ``folder`` holds no ``model.json``.
        ValueError: a file is missing, truncated or edited (one line that names it).
    """
    meta_path = folder / MODEL_FILE
    if not meta_path.is_file():
        raise FileNotFoundError(f"{folder} holds no self-model (no {MODEL_FILE})")
    try:
        meta = fileio.read_json(meta_path)
        resolution, embed, sums = int(meta["resolution"]), int(meta["embed"]), list(meta["sha256"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{meta_path} is not a self-model's description ({err})") from None
    graphs = []
    for name, expected in zip(ARM_FILES, [*sums, None, None], strict=False):
        path = folder / name
        try:
            graph = path.read_bytes()
        except OSError as err:
            raise ValueError(f"{path} cannot be read ({err.strerror or err})") from None
        if hashlib.sha256(graph).hexdigest() != expected:
            raise ValueError(f"{path} does not match its SHA-256 in {MODEL_FILE}: it was truncated or edited")
        graphs.append(graph)
    model = SelfModel((graphs[0], graphs[1]), resolution, embed, meta)
    if check:
        _check_graphs(folder, model)
    return model


def _check_graphs(folder: Path, model: SelfModel) -> None:
    """Refuse a model whose graphs do not load or do not give (1, embed) and (1, 5) for one R x R image."""
    image = np.zeros((1, model.resolution, model.resolution, 3), dtype=np.uint8)
    for graph, name in zip(model.graphs, ARM_FILES, strict=True):
        try:
            embedding, joints = session(graph, RUN_THREADS).run(["embedding", "joints"], {"images": image})
        except Exception as err:  # noqa: BLE001 - onnxruntime raises its own exception types
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(f"{folder / name} does not run as a self-model's graph ({first[:200]})") from None
        if np.shape(embedding) != (1, model.embed) or np.shape(joints) != (1, ARM_DOF):
            raise ValueError(
                f"{folder / name} gives an embedding of shape {np.shape(embedding)} and joints of shape "
                f"{np.shape(joints)}; {MODEL_FILE} declares (1, {model.embed}) and (1, {ARM_DOF})"
            )


def load_model(folder: Path) -> SelfModel | None:
    """The self-model in ``folder`` if it is whole (each graph matches its checksum), else ``None`` (a warning
    when something is there but damaged)."""
    try:
        return read_model(folder)
    except FileNotFoundError:
        return None
    except ValueError as err:
        log.warning("the self-model %s is damaged (%s); training it again", folder, err)
        return None


def save_model(folder: Path, model: SelfModel) -> None:
    """Write a self-model into ``folder`` whole or not at all (a scratch folder renamed)."""
    scratch = folder.with_name(folder.name + ".partial")
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    for name, graph in zip(ARM_FILES, model.graphs, strict=True):
        fileio.write_bytes(scratch / name, graph)
    meta = {**model.info, "resolution": model.resolution, "embed": model.embed}
    meta["sha256"] = [hashlib.sha256(g).hexdigest() for g in model.graphs]
    fileio.write_json(scratch / MODEL_FILE, meta)
    shutil.rmtree(folder, ignore_errors=True)
    try:
        scratch.rename(folder)
    except OSError:  # another process finished the same model first
        shutil.rmtree(scratch, ignore_errors=True)


def train_model(data: SelfData, settings: NetSettings, log_line: Callable[[str], None] | None = None) -> SelfModel:
    """Train both arms' networks on ``data`` (torch) and export them; what the training measured is in ``info``."""
    from mirror_imitation.perception.selftrain import require_torch, train_arm

    torch = require_torch()
    settings.check_resolution(data.resolution)
    arms = []
    for side in (0, 1):
        images, masks, joints = data.arm(side)
        arms.append(train_arm(images, masks, joints, data.movement, settings, arm=side, log=log_line))
    graphs = tuple(
        onnx_model(a.weights, f"selfmodel_{name}").SerializeToString()
        for a, name in zip(arms, ("right", "left"), strict=True)
    )

    def mean(values: list[float]) -> float | None:
        return _finite(float(np.mean(values)))

    info = {
        "train_nmae_percent": mean([a.train_nmae for a in arms]),
        "heldout_nmae_percent": mean([a.val_nmae for a in arms]),
        "per_arm": [
            {"train_nmae_percent": _finite(a.train_nmae), "heldout_nmae_percent": _finite(a.val_nmae)} for a in arms
        ],
        "train_loss": [[round(v, 6) for v in a.train_loss] for a in arms],
        "heldout_loss": [[_finite(v, 6) for v in a.val_loss] for a in arms],
        "train_seconds": round(sum(a.seconds for a in arms), 2),
        "frames": len(data),
        "data_checksum": data.checksum,
        "settings": settings.net_dict(),
        "torch_version": torch.__version__,
        "package_version": __version__,
    }
    return SelfModel(graphs, data.resolution, settings.embed, info)  # type: ignore[arg-type]


def _finite(value: float, digits: int = 4) -> float | None:
    """``value`` rounded, or ``None`` when it is not finite (no held-out frames): JSON has no NaN."""
    return round(value, digits) if np.isfinite(value) else None


def load_or_train(
    data: SelfData, settings: NetSettings, *, cache: bool = True, log_line: Callable[[str], None] | None = None
) -> SelfModel:
    """The self-model of ``data`` and ``settings``: from the cache (no torch needed), else trained and cached."""
    folder = model_dir(data.checksum, settings, data.resolution)
    if cache:
        found = load_model(folder)
        if found is not None:
            return found
    from mirror_imitation.perception.selftrain import THREADS

    log.info(
        "training the self-model on %d self-images (%d epochs per arm, %d threads); it is kept in the cache",
        len(data),
        settings.epochs,
        THREADS,
    )
    t0 = time.perf_counter()
    model = train_model(data, settings, log_line)
    log.info("trained the self-model in %.1f s (%s)", time.perf_counter() - t0, folder.name)
    if cache:
        try:
            save_model(folder, model)
        except OSError as err:
            log.warning("the self-model could not be kept in the cache (%s); the run goes on without keeping it", err)
    return model


def model_report(model: SelfModel, seconds_selfimages: float | None = None) -> dict[str, Any]:
    """What ``metrics.json`` says of a fitted self-model: its errors on its own training and held-out mirror
    frames, its frames, the seconds of its self-images (when made now) and of its training, its ms a frame."""
    info = model.info
    report = {
        "train_nmae_percent": info.get("train_nmae_percent"),
        "heldout_nmae_percent": info.get("heldout_nmae_percent"),
        "per_arm": info.get("per_arm"),
        "frames": info.get("frames"),
        "seconds_training": info.get("train_seconds"),
        "ms_per_frame": round(ms_per_frame(model), 3),
        "model": model.identity,
    }
    if seconds_selfimages is not None:
        report["seconds_selfimages"] = round(seconds_selfimages, 2)
    return report


def ms_per_frame(model: SelfModel, frames: int = 64, repeats: int = 3) -> float:
    """Milliseconds a frame (both arms) of the fitted model with onnxruntime, median of ``repeats`` batches."""
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(frames, model.resolution, model.resolution, 3), dtype=np.uint8)
    model.run(0, images[:1])
    model.run(1, images[:1])
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.run(0, images)
        model.run(1, images)
        runs.append((time.perf_counter() - t0) * 1000.0 / frames)
    return float(np.median(runs))
