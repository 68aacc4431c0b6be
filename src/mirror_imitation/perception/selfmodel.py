"""The self-model: a key the robot learns at the mirror, run with onnxruntime, cached by its data and settings.

Two ONNX graphs (one per arm, :mod:`~mirror_imitation.perception.selfnet`)
read each arm's focused image half and give an embedding and the arm's
joints. :class:`SelfModelEncoder` is an image encoder whose keys are the
embedding of each arm (``selfmodel:embed``) or the predicted moving joints
scaled to [-1, 1] by their ranges (``selfmodel:joints``), right arm's block
first, cut as the per-arm key is cut (it is a
:class:`~mirror_imitation.perception.halves.HalvesEncoder`). It must be
fitted before use, like a focus: :func:`load_or_train` trains it on
self-images (:mod:`~mirror_imitation.perception.selftrain`, torch) or reads
it from the cache, where it is named by the SHA-256 of the self-images'
content and every training setting, and holds ``right.onnx``, ``left.onnx``
and ``model.json`` (the checksum of each graph, the training curves and
errors). A cached model runs without torch; a graph whose checksum does not
match is named in one warning and trained again. The registry's entry with no
model fitted is an untrained network of random weights (a control, like
``random-vit``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mirror_imitation import __version__, fileio
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.images import as_image_batch, resize_images
from mirror_imitation.perception.selfnet import (
    ARM_DOF,
    ARM_LO,
    ARM_MOVING,
    ARM_SPAN,
    NetSettings,
    onnx_model,
    random_weights,
    scaled_joints,
    session,
)

log = logging.getLogger(__name__)

KINDS = ("embed", "joints")
"""What a self-model's key is: its embedding per arm, or its predicted moving joints scaled to [-1, 1]."""
MODEL_FORMAT = 1
"""The version of how a self-model is trained and stored (part of its cache name)."""
ARM_FILES = ("right.onnx", "left.onnx")
MODEL_FILE = "model.json"
RUN_THREADS = 1
"""onnxruntime threads of a fitted self-model (as the VAE codec runs)."""


class SelfData(Protocol):
    """What a self-model is trained on (:class:`~mirror_imitation.experiment.selfimages.SelfImages` is one)."""

    movement: np.ndarray
    checksum: str

    @property
    def resolution(self) -> int: ...

    def __len__(self) -> int: ...

    def arm(self, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass
class SelfModel:
    """A fitted self-model: each arm's graph (serialised), its resolution and what its training measured."""

    graphs: tuple[bytes, bytes]
    resolution: int
    embed: int
    info: dict[str, Any] = field(default_factory=dict)
    _sessions: list[Any] = field(default_factory=list, repr=False)

    @property
    def identity(self) -> str:
        """A short hash of both graphs: names the keys this model makes."""
        sha = hashlib.sha256(self.graphs[0])
        sha.update(self.graphs[1])
        return sha.hexdigest()[:12]

    def run(self, side: int, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arm ``side``'s (0: right) embedding (N, E) and joints (N, 5) degrees of uint8 (N, R, R, 3) halves."""
        if not self._sessions:
            self._sessions.extend(session(g, RUN_THREADS) for g in self.graphs)
        embedding, joints = self._sessions[side].run(["embedding", "joints"], {"images": images})
        return embedding, joints


def untrained(settings: NetSettings, resolution: int, seed: int = 0) -> SelfModel:
    """A self-model of random weights (no torch): the registry's control, and what tests run on."""
    graphs = tuple(onnx_model(random_weights(settings, resolution, seed + side)).SerializeToString() for side in (0, 1))
    return SelfModel(graphs, resolution, settings.embed, {"untrained": True})  # type: ignore[arg-type]


class SelfModelEncoder(HalvesEncoder):
    """Keys of a self-model: each arm's half (cut as the per-arm key is, at the focus's split) through its arm's net.

    Args:
        kind: ``embed`` (the embedding per arm) or ``joints`` (the 4 moving joints per arm, scaled to [-1, 1]).
        embed: the embedding's width (the key's width per arm for ``embed``).
        mirrored: the images are mirror views (see :class:`HalvesEncoder`).
        name: the keys' name (a fitted model of a config is named by what decides it).
        model: the fitted model (``None``: fit it with :meth:`fit` before encoding).
    """

    def __init__(
        self,
        kind: str = "embed",
        embed: int = 64,
        *,
        mirrored: bool = True,
        name: str | None = None,
        model: SelfModel | None = None,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"selfmodel:KIND takes a kind of {', '.join(KINDS)}, got {kind!r}")
        super().__init__(_Width(embed if kind == "embed" else ARM_MOVING), mirrored=mirrored)
        self.kind = kind
        self.model = model
        self.name = name or f"selfmodel:{kind}"
        self._heads: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def fitted(self) -> bool:
        """Whether a model is fitted."""
        return self.model is not None

    def fit(self, model: SelfModel) -> None:
        """Fit the encoder with a trained (or cached) model."""
        if model.embed * 2 != self.dim and self.kind == "embed":
            raise ValueError(f"the self-model's embedding is {model.embed} wide, the keys expect {self.dim // 2}")
        self.model = model
        self._heads = {}

    def _model(self) -> SelfModel:
        if self.model is None:
            raise RuntimeError("the self-model is not fitted: fit it (Pipeline.fit_selfmodel) before encoding")
        return self.model

    def arm_outputs(self, images: np.ndarray, split: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per arm (right first): the embedding and the joints (degrees) of each image's half."""
        model = self._model()
        size = (model.resolution, model.resolution)
        halves = self.halves(images, split)
        return [model.run(side, resize_images(half, size, resample="box")) for side, half in enumerate(halves)]

    def encode(self, images: np.ndarray, split: np.ndarray | None = None) -> np.ndarray:
        """Keys (N, dim) float32: the right arm's block, then the left's."""
        outputs = self.arm_outputs(as_image_batch(images), split)
        if self.kind == "embed":
            blocks = [embedding for embedding, _ in outputs]
        else:
            blocks = [scaled_joints(joints)[:, :ARM_MOVING] for _, joints in outputs]
        return np.hstack(blocks).astype(np.float32)

    def postures_of_keys(self, keys: np.ndarray) -> np.ndarray:
        """The postures (N, 10) degrees the network reads from its own keys (the direct answer; wrists at 0)."""
        keys = np.asarray(keys, dtype=np.float64)
        half = keys.shape[1] // 2
        arms = []
        for side in (0, 1):
            block = keys[:, side * half : (side + 1) * half]
            if self.kind == "embed":
                scaled = block @ self._head(side)[0].T + self._head(side)[1]
            else:
                scaled = np.hstack([block, np.full((len(block), 1), (0.0 - ARM_LO[4]) / ARM_SPAN[4] * 2 - 1)])
            degrees = (scaled + 1.0) / 2.0 * ARM_SPAN + ARM_LO
            degrees[:, 4] = 0.0  # the wrist never moves
            arms.append(degrees)
        return np.hstack(arms)

    def _head(self, side: int) -> tuple[np.ndarray, np.ndarray]:
        """Arm ``side``'s head (W, b), read from its graph."""
        from onnx import load_model_from_string, numpy_helper

        if side not in self._heads:
            graph = load_model_from_string(self._model().graphs[side]).graph
            found = {t.name: numpy_helper.to_array(t) for t in graph.initializer if t.name.startswith("head.")}
            self._heads[side] = (found["head.W"].astype(np.float64), found["head.b"].astype(np.float64))
        return self._heads[side]

    def __repr__(self) -> str:
        return f"SelfModelEncoder({self.kind!r}, dim={self.dim}, fitted={self.fitted})"


class _Width:
    """A stand-in inner encoder: only its width (each arm's block), for :class:`HalvesEncoder`'s bookkeeping."""

    name = "selfmodel"

    def __init__(self, dim: int) -> None:
        self.dim = dim


def selfmodel_factory(arg: str | None, *, pooling: str, batch_size: int, **options: Any) -> SelfModelEncoder:
    """The ``selfmodel:embed|joints`` registry entry: with no ``model`` option an untrained network (a control)."""
    kind = arg or "embed"
    model = options.pop("model", None)
    settings = options.pop("settings", None) or NetSettings()
    resolution = int(options.pop("resolution", 64))
    if options:
        raise ValueError(
            f"the selfmodel encoder takes the options model, settings and resolution, got {sorted(options)}"
        )
    if model is None:
        model = untrained(settings, resolution, settings.train_seed)
        return SelfModelEncoder(kind, settings.embed, model=model, name=f"selfmodel:{kind}(untrained)")
    return SelfModelEncoder(kind, model.embed, model=model)


def check_kind(arg: str | None) -> None:
    """Refuse a ``selfmodel:KIND`` of another kind."""
    if arg is not None and arg not in KINDS:
        raise ValueError(f"selfmodel:KIND takes a kind of {', '.join(KINDS)}, got {arg!r} (e.g. selfmodel:embed)")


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
