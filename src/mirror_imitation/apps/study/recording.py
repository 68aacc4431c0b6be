"""Recordings: what a study computes once and replays in many cells, in a content-addressed cache.

A phase-1 key is a pure function of (posture, scene, camera, encoder,
pooling), and the babbling stream is a pure function of (seed, step, path,
latent range, mirror, present-test, VAE, body). So the first N frames of a
stream, as (posture, value, key), serve every cell that shares those
settings, whatever its t, d, eps or rule. Likewise the twin's keys for the
test sets serve every cell that shares (test set, twin appearance and view,
encoder, pooling, VAE, body).

Each recording is named by the hash of everything that determines it
(:func:`stream_spec`, :func:`twin_spec`) and written atomically as one
``.npz`` under ``<cache>/recordings/``. A file that cannot serve its cells
(damaged, without an array it needs, arrays of the wrong shape, keys of
another width than the encoder makes, a test set missing, or a stream whose
postures no longer match the babbling) is named in a warning and recorded
again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import __version__, fileio
from mirror_imitation.core.joints import N_DOF
from mirror_imitation.experiment.config import LATER_DEFAULTS, ExperimentConfig, without_later_defaults
from mirror_imitation.experiment.phase1 import Frame, observe
from mirror_imitation.experiment.phase2 import TwinSource
from mirror_imitation.experiment.pipeline import Pipeline, build
from mirror_imitation.perception.focus import parse_focus
from mirror_imitation.perception.focused import encode_kept
from mirror_imitation.sim.backdrop import WALL_VERSION, background_kind
from mirror_imitation.sim.scene import Scene, parse_scene, twin_look

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
WARMUP_DRAW = 2
"""The version of how a focus's warm-up postures are drawn (part of a focused recording's name)."""


def recordings_dir() -> Path:
    """The folder of the study recordings inside the package's cache."""
    return fileio.cache_dir() / "recordings"


def _section(config: ExperimentConfig, name: str) -> dict[str, Any]:
    """A config section without the later knobs at their defaults (see ``without_later_defaults``)."""
    return without_later_defaults({name: config.to_dict()[name]})[name]


def _keys(config: ExperimentConfig) -> dict[str, Any]:
    """How the keys are made: the encoder, its pooling, (per arm) the image halves, and the focus (unless
    ``none``: its canonical spec, which also fixes its warm-up's length)."""
    out: dict[str, Any] = {"encoder": config.perception.encoder, "pooling": config.perception.pooling}
    if config.memory.per_arm:
        out["halves"] = True
    if config.perception.focus != "none":
        out["focus"] = config.perception.focus
        out["warmup_draw"] = WARMUP_DRAW
    return out


def _scene(spec: str) -> dict[str, Any] | None:
    """What decides a scene's pixels, or ``None`` for the clean scene (so older recordings keep their names)."""
    scene = parse_scene(spec)
    return None if scene.is_clean else scene.fingerprint()


def stream_spec(config: ExperimentConfig) -> dict[str, Any]:
    """Everything that decides a config's phase-1 frames (not t, d, eps, rule, max_frames).

    A scene other than the clean one is part of it.
    """
    p1 = config.phase1
    spec = {
        "kind": "stream",
        "format": FORMAT_VERSION,
        "package": __version__,
        "body": config.body.backend,
        **_keys(config),
        "posture": _section(config, "posture") | {"dataset_seed": None, "dataset_n": None},
        "seed": p1.seed,
        "step_deg": p1.step_deg,
        "path": p1.path,
        "latent_range": p1.latent_range,
        "mirror": p1.mirror,
        "present_test": p1.present_test,
        **{k: v for k, v in _section(config, "phase1").items() if k in LATER_DEFAULTS["phase1"]},
    }
    scene = _scene(p1.scene)
    if scene is not None:
        spec["scene"] = scene
    return spec


def twin_spec(config: ExperimentConfig) -> dict[str, Any]:
    """Everything that decides the twin's keys of a config's test sets (a clean twin scene adds nothing)."""
    phase2 = _section(config, "phase2")
    scene = _scene(phase2.pop("scene", "clean"))
    if scene is not None:
        phase2["scene"] = scene
    if background_kind(config.phase2.background) == "file":
        phase2["background"] = Scene(background=config.phase2.background).fingerprint()
    seen = twin_look(parse_scene(config.phase2.scene), config.phase2.color, config.phase2.background)[1]
    if background_kind(config.phase2.background) != "color" and seen.world_backdrop:
        phase2["backdrop"] = f"world-{WALL_VERSION}"  # the photo of --background is a wall in the world
    spec = {
        "kind": "twin",
        "format": FORMAT_VERSION,
        "package": __version__,
        "body": config.body.backend,
        **_keys(config),
        "posture": _section(config, "posture"),
        "mirror": config.phase1.mirror,
        "phase2": phase2,
    }
    if config.perception.focus != "none":
        spec["dataset"] = {"dataset_seed": config.posture.dataset_seed, "dataset_n": config.posture.dataset_n}
    if parse_focus(config.perception.focus).name == "align":
        spec["aligned_to"] = spec_hash(stream_spec(config))
    return spec


def spec_hash(spec: dict[str, Any]) -> str:
    """The content address of a recording spec."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StreamRecording:
    """The first frames of one babbling stream: postures (N, 10), values (N, k), keys (N, n), the
    ``encoder`` name that made the keys and, behind a focus, each frame's keep fraction (N,)."""

    postures: np.ndarray
    values: np.ndarray
    keys: np.ndarray
    encoder: str
    keep: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.postures)

    def head(self, n: int) -> StreamRecording:
        """The first ``n`` frames."""
        keep = None if self.keep is None else self.keep[:n]
        return StreamRecording(self.postures[:n], self.values[:n], self.keys[:n], self.encoder, keep)

    def frames(self) -> list[Frame]:
        """The recorded frames, in order, as :class:`Frame` objects for the phase-1 step."""
        keep = [None] * len(self) if self.keep is None else [float(k) for k in self.keep]
        return [Frame(i, self.postures[i], self.values[i], self.keys[i], keep[i]) for i in range(len(self))]


@dataclass(frozen=True)
class TwinRecording:
    """The twin's keys for each test set, by set key (showcase first), and behind a focus each
    image's keep fraction."""

    keys: dict[str, np.ndarray]
    keep: dict[str, np.ndarray] | None = None


def _load(path: Path) -> dict[str, np.ndarray] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        log.warning("the recording %s is damaged (%s); recording it again", path, err)
        return None


def _stale(path: Path, problem: str | None) -> bool:
    """Report a recording that cannot be used (``problem`` says why); ``True`` if there is a problem."""
    if problem is not None:
        log.warning("the recording %s %s; recording it again", path, problem)
    return problem is not None


def _stream_problem(data: Mapping[str, np.ndarray], key_dim: int | None) -> str | None:
    """What makes a loaded stream file unusable, or ``None``."""
    missing = [k for k in ("postures", "values", "keys", "encoder") if k not in data]
    if missing:
        return f"lacks {', '.join(missing)}"
    postures, values, keys = data["postures"], data["values"], data["keys"]
    if postures.ndim != 2 or postures.shape[1] != N_DOF:
        return f"holds postures of shape {postures.shape}, not (N, {N_DOF})"
    n = len(postures)
    for name, array in (("values", values), ("keys", keys)):
        if array.ndim != 2 or len(array) != n:
            return f"holds {name} of shape {array.shape} for {n} postures"
    if key_dim is not None and keys.shape[1] != key_dim:
        return f"holds keys of width {keys.shape[1]}, but its encoder makes keys of width {key_dim}"
    return None


def stream_path(config: ExperimentConfig) -> Path:
    """The cache file of a config's babbling stream."""
    return recordings_dir() / f"stream-{spec_hash(stream_spec(config))}.npz"


def twin_path(config: ExperimentConfig) -> Path:
    """The cache file of a config's twin keys."""
    return recordings_dir() / f"twin-{spec_hash(twin_spec(config))}.npz"


def _load_stream_file(config: ExperimentConfig, key_dim: int | None) -> dict[str, np.ndarray] | None:
    path = stream_path(config)
    data = _load(path)
    if data is None or _stale(path, _stream_problem(data, key_dim)):
        return None
    return data


def load_stream(config: ExperimentConfig, at_least: int, key_dim: int | None = None) -> StreamRecording | None:
    """A cached stream recording of at least ``at_least`` frames (with keys ``key_dim`` wide, if given), if any."""
    data = _load_stream_file(config, key_dim)
    if data is None or len(data["postures"]) < at_least:
        return None
    return StreamRecording(data["postures"], data["values"], data["keys"], str(data["encoder"]), data.get("keep"))


def record_stream(
    config: ExperimentConfig, n_frames: int, pipe: Pipeline | None = None, key_dim: int | None = None
) -> StreamRecording:
    """Record (or read from the cache) the first ``n_frames`` frames of a config's babbling stream.

    A shorter cached recording is extended, not made again: the postures it
    holds are passed through without rendering or encoding (they are cheap
    to regenerate and checked against the cache), and only the new frames
    are rendered and encoded. A cached recording that does not match the
    stream any more, or whose keys are not ``key_dim`` wide, is made again.
    """
    if pipe is not None:
        key_dim = pipe.encoder.dim
    path = stream_path(config)
    old = _load_stream_file(config, key_dim)
    if old is not None and len(old["postures"]) >= n_frames:
        keep = old.get("keep")
        cached = StreamRecording(old["postures"], old["values"], old["keys"], str(old["encoder"]), keep)
        return cached.head(n_frames)
    pipe = pipe or build(config)
    if old is not None and key_dim is None and _stale(path, _stream_problem(old, pipe.encoder.dim)):
        old = None
    flip = config.phase1.flip
    body = pipe.learner()
    try:
        encoder = pipe.stream_encoder(pipe.learner_focus(body))
        stream = pipe.babble(body)
        have = 0 if old is None else len(old["postures"])
        for i in range(0, have, 2 if flip else 1):
            if not np.array_equal(next(stream), old["postures"][i]):  # type: ignore[index]
                _stale(path, f"does not match its babbling stream from frame {i} on (made by another version?)")
                old, have = None, 0
                body.close()
                body = pipe.learner()
                stream = pipe.babble(body)
                break
        more = n_frames - have + (flip and (n_frames - have) % 2)  # a flipped stream stays in whole pairs
        masks = pipe.focus.needs_masks
        frames = list(observe(body, encoder, pipe.codec, stream, limit=more, flip=flip, masks=masks))
    finally:
        body.close()
    new = {
        "postures": np.stack([f.posture for f in frames]),
        "values": np.stack([f.value for f in frames]),
        "keys": np.stack([f.key for f in frames]),
    }
    if frames[0].keep is not None:
        new["keep"] = np.array([f.keep for f in frames])
    if old is not None:
        new = {k: np.concatenate([old[k], part]) for k, part in new.items()}
    rec = StreamRecording(new["postures"], new["values"], new["keys"], pipe.key_name, new.get("keep"))
    fileio.write_npz(
        path,
        **new,
        encoder=np.array(rec.encoder),
        spec=np.array(json.dumps(stream_spec(config), sort_keys=True)),
    )
    return rec


def _twin_problem(keys: Mapping[str, np.ndarray], shown: Mapping[str, int] | None, key_dim: int | None) -> str | None:
    """What makes a loaded twin file unusable for test sets of ``shown`` postures each (by set key), or ``None``."""
    if not keys:
        return "holds no keys"
    for name, array in keys.items():
        if array.ndim != 2:
            return f"holds keys/{name} of shape {array.shape}, not (N, width)"
        if key_dim is not None and array.shape[1] != key_dim:
            return f"holds keys/{name} of width {array.shape[1]}, but its encoder makes keys of width {key_dim}"
    widths = {array.shape[1] for array in keys.values()}
    if len(widths) > 1:
        return f"holds keys of several widths {sorted(widths)}"
    for name, n in (shown or {}).items():
        if name not in keys:
            return f"lacks the keys of the test set {name!r}"
        if len(keys[name]) != n:
            return f"holds {len(keys[name])} keys for the test set {name!r} of {n} postures"
    return None


def load_twin(
    config: ExperimentConfig, shown: Mapping[str, int] | None = None, key_dim: int | None = None
) -> TwinRecording | None:
    """The cached twin keys of a config's test sets, if recorded (and, when given, for test sets of
    ``shown`` postures each, by set key, with keys ``key_dim`` wide)."""
    path = twin_path(config)
    data = _load(path)
    if data is None:
        return None
    keys = {k.removeprefix("keys/"): v for k, v in data.items() if k.startswith("keys/")}
    if _stale(path, _twin_problem(keys, shown, key_dim)):
        return None
    keep = {k.removeprefix("keep/"): v for k, v in data.items() if k.startswith("keep/")}
    return TwinRecording(keys, keep or None)


def shown_counts(pipe: Pipeline) -> dict[str, int]:
    """How many postures the twin shows per test set of a pipeline (what its twin recording must hold)."""
    return {key: len(ts.shown) for key, ts in pipe.test_sets.items()}


def record_twin(config: ExperimentConfig, pipe: Pipeline | None = None) -> TwinRecording:
    """Record (or read from the cache) the twin's keys for every test set of a config."""
    pipe = pipe or build(config)
    cached = load_twin(config, shown_counts(pipe), pipe.encoder.dim)
    if cached is not None:
        return cached
    twin = pipe.twin()
    learner = pipe.learner() if pipe.focus.name == "align" else None
    try:
        encoder = pipe.stream_encoder(pipe.twin_focus(twin, learner))
        encoded = {
            key: _twin_keys(encoder, TwinSource(twin, ts.shown, pipe.focus.needs_masks))
            for key, ts in pipe.test_sets.items()
        }
    finally:
        twin.close()
        if learner is not None:
            learner.close()
    keys = {k: v[0] for k, v in encoded.items()}
    keep = {k: v[1] for k, v in encoded.items() if v[1] is not None}
    arrays = {f"keys/{k}": v for k, v in keys.items()} | {f"keep/{k}": v for k, v in keep.items()}
    fileio.write_npz(twin_path(config), spec=np.array(json.dumps(twin_spec(config), sort_keys=True)), **arrays)
    return TwinRecording(keys, keep or None)


def _twin_keys(encoder: object, source: TwinSource) -> tuple[np.ndarray, np.ndarray | None]:
    """The keys (and keep fractions) of every image the twin shows, as phase 2 encodes them."""
    images = np.stack(list(source))
    return encode_kept(encoder, images, np.stack(source.masks) if source.masks else None)


def cache_report() -> dict[str, float]:
    """How many recordings the cache holds and their size in MB."""
    files = list(recordings_dir().glob("*.npz")) if recordings_dir().is_dir() else []
    return {"recordings": len(files), "megabytes": round(sum(f.stat().st_size for f in files) / 1e6, 2)}
