"""The self-model: a key the robot learns at the mirror, run with onnxruntime, cached by its data and settings.

Two ONNX graphs (one per arm, :mod:`~mirror_imitation.perception.selfnet`)
read each arm's focused image half and give an embedding and the arm's
joints. :class:`SelfModelEncoder` is an image encoder whose keys are the
embedding of each arm (``selfmodel:embed``) or the predicted moving joints
scaled to [-1, 1] by their ranges (``selfmodel:joints``), right arm's block
first, cut as the per-arm key is cut (it is a
:class:`~mirror_imitation.perception.halves.HalvesEncoder`). It must be
fitted before use, like a focus: :func:`~mirror_imitation.perception.selfmodel_cache.load_or_train` trains it on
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
import logging
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.images import as_image_batch, resize_images
from mirror_imitation.perception.selfnet import (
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
