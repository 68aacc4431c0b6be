"""Self-images: the learner babbles N frames at the mirror and keeps each arm's focused image half with its joints.

What a self-model learns from (see :mod:`mirror_imitation.perception.selfmodel`):
every frame the robot babbles is an example that nobody labelled, since it
sees itself and feels its joints. The learner babbles with its own policy (the
config's, or the goals, step and seed of the ``selfmodel`` section), each frame
is rendered (by the render workers when asked; with the renderer's mask when
the focus reads it), focused by the focus fitted to the learner's warm-up, cut
at the focus's split exactly as the per-arm key cuts it, and each half is kept
at R x R (uint8 RGB, resized as ``pixels:R`` resizes) with its share of the
focus's mask (bool), the frame's 10 joint angles (degrees) and its babbling
movement (so a validation split can hold out whole movements).

They are cached in the key cache, one ``.npz`` named by everything that
decides them (:func:`~mirror_imitation.experiment.config.identity.selfimages_spec`),
written atomically with a SHA-256 of its content; a truncated, edited or
foreign file is named in one warning and made again (:mod:`.recordfiles`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mirror_imitation.core.joints import N_DOF
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import selfimages_file, selfimages_spec, spec_hash
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser, babble_with_goals
from mirror_imitation.experiment.keycache import recordings_dir
from mirror_imitation.experiment.recordfiles import read_recording, rejected, write_recording
from mirror_imitation.experiment.warmup import render_warmup
from mirror_imitation.perception.fitted import FittedFocus, crop_to_masks, shift_images
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.images import resize_images
from mirror_imitation.sim import Body

if TYPE_CHECKING:
    from mirror_imitation.perception.selfmodel import SelfModelEncoder

log = logging.getLogger(__name__)

RENDER_CHUNK = 16
"""Postures sent to a render worker at a time."""


@dataclass(frozen=True)
class SelfImages:
    """N self-images: each arm's image half (N, R, R, 3) uint8 and mask (N, R, R) bool, right arm first,
    the ``postures`` (N, 10) degrees, each frame's babbling ``movement`` (N,) and the focus's ``keep`` (N,).

    ``checksum`` is the SHA-256 of the content (what a self-model is cached by); ``seconds`` what making
    them took (0 when read from the cache).
    """

    right: np.ndarray
    left: np.ndarray
    right_mask: np.ndarray
    left_mask: np.ndarray
    postures: np.ndarray
    movement: np.ndarray
    keep: np.ndarray
    checksum: str
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.postures)

    @property
    def resolution(self) -> int:
        """R, the side of every half."""
        return int(self.right.shape[1])

    def arm(self, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arm ``side``'s (0: right, 1: left) images, masks and its 5 joints (N, 5) degrees."""
        images, masks = (self.right, self.right_mask) if side == 0 else (self.left, self.left_mask)
        return images, masks, self.postures[:, 5 * side : 5 * side + 5]


ARRAYS = ("right", "left", "right_mask", "left_mask", "postures", "movement", "keep")


def selfimages_path(config: ExperimentConfig) -> Path:
    """Where the self-images of a config live in the key cache."""
    return recordings_dir() / selfimages_file(config)


def self_policy(config: ExperimentConfig, chooser: Callable[..., GoalChooser]) -> BabblingPolicy:
    """How the learner babbles its self-images: the ``selfmodel`` section's goals, step and seed, else phase 1's.

    ``chooser(rng, kind=...)`` builds the goal chooser (the pipeline's, so the goals come from its codec and repertoire).
    """
    p1, sm = config.phase1, config.selfmodel
    seed = p1.seed if sm.seed is None else sm.seed
    kind = p1.goals if sm.goals is None else sm.goals
    step = p1.step_deg if sm.step_deg is None else sm.step_deg
    return BabblingPolicy(chooser(np.random.default_rng(seed), kind=kind), step, p1.path)


def babbled(body: Body, policy: BabblingPolicy, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The first ``n`` postures (n, 10) the body takes as ``policy`` babbles, and each one's movement (n,).

    The body is put back in the posture it had.
    """
    start = body.posture.copy()
    postures, movement = np.empty((n, N_DOF)), np.empty(n, dtype=np.int64)
    current, index = None, 0
    try:
        stream = babble_with_goals(body, policy)
        for i in range(n):
            posture, goal = next(stream)
            if goal is not None and goal is not current:
                current, index = goal, index + (i > 0)
            postures[i], movement[i] = posture, index
    finally:
        body.set_posture(start)
    return postures, movement


def _rendered(
    body: Body, backend: str, postures: np.ndarray, masks: bool, workers: object
) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """(images, masks or None) of ``postures``, a chunk at a time: here with masks, else by the render workers."""
    if masks or not workers:
        for i in range(0, len(postures), RENDER_CHUNK):
            yield render_warmup(body, postures[i : i + RENDER_CHUNK], masks)  # the body is put back each time
        return
    from mirror_imitation.experiment.overlap import rendered_chunks

    for images in rendered_chunks(body, backend, postures, chunk=RENDER_CHUNK, workers=workers):  # type: ignore[arg-type]
        yield images, None


def _as_image(masks: np.ndarray) -> np.ndarray:
    """Bool masks (N, H, W) as uint8 RGB images (255 where kept), to be cut and resized as the images are."""
    return np.repeat(masks[..., None].astype(np.uint8) * np.uint8(255), 3, axis=-1)


def focused_masks(focus: FittedFocus, found: np.ndarray) -> np.ndarray:
    """The focus's masks (N, H, W) in the focused images' frame: shifted (and cropped) as the images were."""
    if focus.identity:
        return found
    blank = np.zeros((*found.shape, 3), dtype=np.uint8)
    _, kept = shift_images(blank, found, *focus.shift)
    if dict(focus.spec.params).get("crop", 0):
        cropped, _ = crop_to_masks(_as_image(kept), kept, np.zeros(len(kept)))
        kept = cropped[..., 0] >= 128
    return kept


def arm_halves(
    halves: HalvesEncoder, focus: FittedFocus, images: np.ndarray, size: int, masks: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Focus uint8 images (N, H, W, 3), cut them as the per-arm key does, each half resized (box) to size x size.

    Returns the right arm's halves and the left arm's (N, size, size, 3), both halves' masks (2, N, size, size)
    and each image's keep fraction (N,). ``masks``: the renderer's robot masks, for a focus that reads them.
    """
    out = focus.apply(images, masks)
    split = None if focus.identity else out.split
    right, left = halves.halves(out.images, split)
    kept = focused_masks(focus, out.masks)
    mask_right, mask_left = halves.halves(_as_image(kept), split)
    small = [resize_images(h, (size, size), resample="box") for h in (right, left, mask_right, mask_left)]
    return small[0], small[1], np.stack([small[2][..., 0] >= 128, small[3][..., 0] >= 128]), out.keep


class _NoEncoder:
    """The inner encoder of a :class:`HalvesEncoder` used only to cut halves."""

    name = "none"
    dim = 0


def halves_cutter(mirrored: bool) -> HalvesEncoder:
    """A :class:`HalvesEncoder` that only cuts (the per-arm key's halves, right arm's first)."""
    return HalvesEncoder(_NoEncoder(), mirrored=mirrored)


def make_selfimages(
    config: ExperimentConfig,
    body: Body,
    focus: FittedFocus,
    policy: BabblingPolicy,
    *,
    workers: object = 0,
    progress: Callable[[int], None] | None = None,
) -> SelfImages:
    """Babble, render, focus and cut ``config.selfmodel.frames`` self-images with ``body`` (put back where it was)."""
    sm = config.selfmodel
    t0 = time.perf_counter()
    postures, movement = babbled(body, policy, sm.frames)
    halves = halves_cutter(config.phase1.mirror)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("right", "left", "masks", "keep")}
    for images, masks in _rendered(body, config.body.backend, postures, focus.spec.needs_masks, workers):
        right, left, kept, keep = arm_halves(halves, focus, images, sm.resolution, masks)
        for key, value in (("right", right), ("left", left), ("masks", kept), ("keep", keep)):
            parts[key].append(value)
        if progress:
            progress(len(images))
    masks_all = np.concatenate(parts["masks"], axis=1)
    arrays = {
        "right": np.concatenate(parts["right"]),
        "left": np.concatenate(parts["left"]),
        "right_mask": masks_all[0],
        "left_mask": masks_all[1],
        "postures": postures,
        "movement": movement,
        "keep": np.concatenate(parts["keep"]).astype(np.float64),
    }
    return SelfImages(**arrays, checksum=content_checksum(arrays), seconds=time.perf_counter() - t0)


def content_checksum(arrays: dict[str, np.ndarray]) -> str:
    """The SHA-256 of self-images' arrays (names, types, shapes and bytes), as the key cache checks files."""
    from mirror_imitation.experiment.recordfiles import content_digest

    return content_digest({k: arrays[k] for k in ARRAYS})


def _problem(data: dict[str, np.ndarray], n: int, size: int) -> str | None:
    """What makes a loaded self-images file unusable for ``n`` frames at ``size`` (said after "the recording PATH")."""
    missing = [k for k in ARRAYS if k not in data]
    if missing:
        return f"lacks {', '.join(missing)}"
    want = {
        "right": ((n, size, size, 3), "u1"),
        "left": ((n, size, size, 3), "u1"),
        "right_mask": ((n, size, size), "b1"),
        "left_mask": ((n, size, size), "b1"),
        "postures": ((n, N_DOF), "f8"),
        "movement": ((n,), "i8"),
        "keep": ((n,), "f8"),
    }
    for key, (shape, kind) in want.items():
        if data[key].shape != shape or data[key].dtype.str[1:] != kind:
            return f"holds {key} of shape {data[key].shape} ({data[key].dtype}), not {shape} ({kind})"
    if not np.isfinite(data["postures"]).all():
        return "is damaged (it holds postures that are not finite)"
    return None


def load_selfimages(config: ExperimentConfig) -> SelfImages | None:
    """The cached self-images of a config if they are there, whole and its own (else a warning for a bad file)."""
    path = selfimages_path(config)
    data = read_recording(path, spec_text(config))
    if data is None:
        return None
    problem = _problem(data, config.selfmodel.frames, config.selfmodel.resolution)
    if problem is not None:
        rejected(path, problem)
        return None
    arrays = {k: data[k] for k in ARRAYS}
    return SelfImages(**arrays, checksum=content_checksum(arrays))


def spec_text(config: ExperimentConfig) -> str:
    """The self-images' spec as the text stored in their file."""
    import json

    return json.dumps(selfimages_spec(config), sort_keys=True)


def write_selfimages(config: ExperimentConfig, images: SelfImages) -> bool:
    """Write a config's self-images into the key cache (atomically, with their checksum)."""
    arrays = {k: getattr(images, k) for k in ARRAYS}
    return write_recording(selfimages_path(config), spec=np.array(spec_text(config)), **arrays)


def selfimages(
    config: ExperimentConfig,
    body: Body,
    focus: FittedFocus,
    policy: BabblingPolicy,
    *,
    workers: object = 0,
    cache: bool = True,
    progress: Callable[[int], None] | None = None,
) -> SelfImages:
    """A config's self-images: from the key cache when they are there and sound, else made (and cached)."""
    if cache:
        found = load_selfimages(config)
        if found is not None:
            return found
    log.info("making %d self-images for the self-model (kept in the key cache)", config.selfmodel.frames)
    made = make_selfimages(config, body, focus, policy, workers=workers, progress=progress)
    if cache:
        write_selfimages(config, made)
    log.info("made %d self-images in %.1f s (%s)", len(made), made.seconds, spec_hash(selfimages_spec(config)))
    return made


def cached_selfmodel(config: ExperimentConfig) -> SelfModelEncoder | None:
    """A config's self-model encoder fitted from the caches alone (its self-images' checksum names its model),
    or ``None`` when either is not there: what a study's replay answers directly with, without a body."""
    from mirror_imitation.experiment.parts import build_encoder
    from mirror_imitation.perception.selfmodel import SelfModelEncoder
    from mirror_imitation.perception.selfmodel_cache import load_model, model_dir

    images = load_selfimages(config)
    if images is None:
        return None
    model = load_model(model_dir(images.checksum, config.selfmodel, images.resolution))
    encoder = build_encoder(config)
    if model is None or not isinstance(encoder, SelfModelEncoder):
        return None
    encoder.fit(model)
    return encoder
