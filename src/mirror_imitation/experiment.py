"""The experiment of the paper (Algorithm 1): learning at the mirror, then imitating a twin.

Phase 1 (mirror): the robot babbles towards G(z) for random latent points z
in [-1, 1]^2 and, at every frame of the movement, encodes what it sees in the
mirror (key k = F(image)) and what it feels (value v = H(posture)); the pair
is stored when the memory's answer A(k) is more than eps from v, until the
memory holds t pairs.

Phase 2 (twin): a second robot takes each test posture; the imitator sees it
through its camera, answers v = A(F(image)), decodes o = G(v) and takes o.
The error is the paper's NMAE between the posture taken and the posture the
imitator should take.

Mirror convention: a mirror swaps left and right, so the robot that learned
at a mirror imitates like a mirror image (it lifts its left arm when the twin
facing it lifts its right). The correct imitation of a twin in posture x is
therefore ``mirror_posture(x)``; test postures are made so that this target
lies on the VAE's manifold (the twin shows the mirror image of G(z)). With
``mirror=False`` phase 1 sees an unflipped front view and the target is x.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .body import MOVING_DOF, as_postures, mirror_posture, nmae_per_posture
from .config import ExperimentConfig, load_postures_file
from .memory import AssociativeMemory
from .perception import ImageEncoder, make_encoder
from .posture import LATENT_DIM, PostureCodec
from .robot import Appearance, Camera, Robot, parse_color

ENCODE_CHUNK = 8
"""Frames rendered before they are encoded together (does not change any result)."""

Progress = Callable[[int], None]


@dataclass
class TestSet:
    """Postures for phase 2: what the twin shows, what the imitator should take, and the raw source."""

    name: str
    shown: np.ndarray
    target: np.ndarray
    raw: np.ndarray | None = None
    latents: np.ndarray | None = None


@dataclass
class Phase1Record:
    """What happened at the mirror: every frame's posture and value, and which pairs were kept."""

    postures: np.ndarray
    values: np.ndarray
    kept: np.ndarray
    cap_hit: bool
    seconds: float


def build_encoder(config: ExperimentConfig) -> ImageEncoder:
    """The image encoder F of a config."""
    return make_encoder(config.encoder, pooling=config.pooling, batch_size=ENCODE_CHUNK)


def load_codec(config: ExperimentConfig) -> PostureCodec:
    """The posture codec (H, G) of a config: its VAE folder or the packaged default."""
    return PostureCodec(config.vae_dir) if config.vae_dir else PostureCodec.default()


def latent_path(codec: PostureCodec, start: np.ndarray, goal: np.ndarray, step_deg: float, resolution: int = 256) -> np.ndarray:
    """Postures G(z) along the straight latent segment start -> goal, about ``step_deg`` apart.

    The segment is decoded finely and a posture is kept whenever some joint
    has moved ``step_deg`` since the last one kept; the goal's posture ends the path.
    """
    s = np.linspace(0.0, 1.0, resolution)[1:, None]
    fine = as_postures(codec.decode(start[None] + s * (goal - start)[None]))
    kept, last = [], as_postures(codec.decode(start))[0]
    for posture in fine[:-1]:
        if np.max(np.abs(posture - last)) >= step_deg:
            kept.append(posture)
            last = posture
    kept.append(fine[-1])
    return np.stack(kept)


def babbling_postures(
    robot: Robot,
    codec: PostureCodec,
    rng: np.random.Generator,
    step_deg: float,
    first: np.ndarray | None = None,
    path: str = "joint",
    latent_range: float = 1.0,
) -> Iterator[np.ndarray]:
    """The postures the robot passes through while babbling, starting with the current one.

    Each movement goes to G(z) for a fresh z uniform in [-r, r]^2 (r =
    ``latent_range``; the paper's r is 1); ``first``
    (latent points) are visited before the random ones. ``path="joint"``
    moves along a straight line in joint space (the robot's motor control);
    ``path="latent"`` along a straight line in the latent space, taking G(z)
    at each step, so every posture passed lies on the VAE's manifold (the
    first movement, from the rest pose, is always a joint-space one).
    """
    yield robot.posture
    queue = [] if first is None else list(np.atleast_2d(first))
    here: np.ndarray | None = None
    while True:
        z = queue.pop(0) if queue else rng.uniform(-latent_range, latent_range, LATENT_DIM)
        if path == "latent" and here is not None:
            for posture in latent_path(codec, here, z, step_deg):
                yield robot.set_posture(posture)
        else:
            yield from robot.move_to(codec.decode(z), step_deg)
        here = z


def run_phase1(
    robot: Robot, encoder: ImageEncoder, codec: PostureCodec, memory: AssociativeMemory, config: ExperimentConfig, first: np.ndarray | None = None, progress: Progress | None = None
) -> Phase1Record:
    """Phase 1 at the mirror (Algorithm 1): fill ``memory`` with up to ``config.t`` pairs."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    stream = babbling_postures(robot, codec, rng, config.step_deg, first, config.path, config.latent_range)
    postures: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    kept: list[bool] = []
    while not memory.full and len(postures) < config.max_frames:
        chunk, images = [], []
        for posture in stream:
            chunk.append(posture)
            images.append(robot.render())
            if len(chunk) == min(ENCODE_CHUNK, config.max_frames - len(postures)):
                break
        keys = encoder.encode(np.stack(images))
        values = codec.encode(np.stack(chunk))
        for posture, key, value in zip(chunk, keys, values):
            added = memory.offer(key, value)
            postures.append(posture)
            seen.append(value)
            kept.append(added)
            if progress and added:
                progress(1)
            if memory.full:
                break
    return Phase1Record(np.stack(postures), np.stack(seen), np.array(kept), not memory.full, time.perf_counter() - t0)


def _targets_to_test_set(name: str, targets: np.ndarray, mirror: bool, raw: np.ndarray | None = None, latents: np.ndarray | None = None) -> TestSet:
    target = as_postures(targets)
    return TestSet(name, mirror_posture(target) if mirror else target, target, raw, latents)


def heldout_indices(n_split: int, n: int, test_seed: int) -> dict[str, np.ndarray]:
    """Disjoint indices into the babbling test split: ``test`` and ``validation`` sets of ``n`` each."""
    if 2 * n > n_split:
        raise ValueError(f"n_test={n} needs {2 * n} postures in the babbling test split, which has {n_split}")
    order = np.random.default_rng(test_seed).permutation(n_split)
    return {"test": np.sort(order[:n]), "validation": np.sort(order[n : 2 * n])}


def test_sets(config: ExperimentConfig, codec: PostureCodec) -> dict[str, TestSet]:
    """The showcase postures and the held-out (or user's) postures of phase 2."""
    from .babbling import load_or_build

    showcase = codec.showcase_latents()
    sets = {"showcase": _targets_to_test_set("showcase", codec.decode(showcase), config.mirror, latents=showcase)}
    if config.postures_file:
        shown = as_postures(load_postures_file(config.postures_file))
        target = mirror_posture(shown) if config.mirror else shown
        sets["postures"] = TestSet("postures", shown, target)
        return sets
    split = load_or_build(config.dataset_config()).test
    raw = split[heldout_indices(len(split), config.n_test, config.test_seed)[config.split]]
    latents = codec.encode(raw)
    sets["heldout"] = _targets_to_test_set(config.split, codec.decode(latents), config.mirror, raw=raw, latents=latents)
    return sets


def imitate(twin: Robot, imitator: Robot, encoder: ImageEncoder, codec: PostureCodec, memory: AssociativeMemory, shown: np.ndarray, progress: Progress | None = None) -> dict[str, np.ndarray]:
    """Phase 2 for a batch of postures: the twin shows each, the imitator answers and takes G(A(F(image)))."""
    images = []
    for posture in shown:
        twin.set_posture(posture)
        images.append(twin.render())
        if progress:
            progress(1)
    keys = encoder.encode(np.stack(images))
    answers, weights = memory.query(keys)
    taken = np.stack([imitator.set_posture(p) for p in codec.decode(answers)])
    return {"answers": answers, "weights": weights, "taken": taken, "images": np.stack(images)}


def summarize(sets: dict[str, TestSet], outcomes: dict[str, dict[str, np.ndarray]], memory: AssociativeMemory, codec: PostureCodec) -> dict[str, object]:
    """The metrics of phase 2: NMAE over 10 and 8 DoF per test set, per posture, and a baseline."""
    main = "postures" if "postures" in sets else "heldout"
    mean_answer = as_postures(codec.decode(memory.values.mean(axis=0)))
    metrics: dict[str, object] = {}
    for key, ts in sets.items():
        taken = outcomes[key]["taken"]
        per = nmae_per_posture(taken, ts.target)
        prefix = "nmae" if key == main else f"nmae_{key}"
        metrics[f"{prefix}_percent"] = float(per.mean())
        metrics[f"{prefix}_moving_percent"] = float(nmae_per_posture(taken, ts.target, MOVING_DOF).mean())
        metrics[f"errors_{key}_percent"] = [round(float(e), 4) for e in per]
        if ts.raw is not None:
            metrics[f"{prefix}_raw_percent"] = float(nmae_per_posture(taken, ts.raw).mean())
        metrics[f"{prefix}_mean_baseline_percent"] = float(nmae_per_posture(np.broadcast_to(mean_answer, ts.target.shape), ts.target).mean())
    metrics["n_postures"] = len(sets[main].target)
    return metrics


def twin_robot(config: ExperimentConfig) -> Robot:
    """The twin: the config's appearance, seen through the imitator's camera (with the view offset)."""
    appearance = Appearance(color=parse_color(config.color), background=parse_color(config.background))
    return Robot(appearance, Camera(offset=config.camera_offset))


def mirror_robot(config: ExperimentConfig) -> Robot:
    """The learner at the mirror: default appearance; sees itself flipped when ``config.mirror``."""
    return Robot(Appearance(), Camera(mirror=config.mirror))

