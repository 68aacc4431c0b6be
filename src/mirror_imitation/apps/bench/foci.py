"""How fast each focus is and how well it finds the body: milliseconds a frame, mask IoU against the renderer's.

- :func:`bench_foci` (part of ``mirror-imitation bench``): for each focus, the
  milliseconds of fitting it to a warm-up of the bench's frames and of focusing
  one frame at a time, as a stream is focused;
- :func:`focus_iou`: the twin of a config shows the validation postures in a
  scene; the focus is fitted to its warm-up, exactly as phase 2 fits it
  (aligned to phase 1's stream for ``align``), and each frame's kept mask is
  compared with the renderer's robot mask (``render_with_mask``): the mean
  intersection over union, the share of the robot found and of the kept
  pixels that are robot, and the IoU against the robot's moving part only
  (the robot's mask less the pixels the robot covers in every one of 20 warm-up
  postures: the torso, the head, the legs), which is what ``motion`` looks for
  (``bench --focus-iou``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mirror_imitation.perception.focus import fit_focus, parse_focus

WARMUP_FRAMES = 20
"""Twin postures whose robot masks all cover a pixel make it part of the still body (for ``iou_moving``)."""


def bench_foci(foci: Sequence[str], images: np.ndarray, repeats: int = 3) -> list[dict[str, Any]]:
    """Per focus: the fit's milliseconds (its warm-up of W frames cycled from ``images``) and the median
    milliseconds a frame of ``apply`` (one frame at a time; ``oracle`` with all-true masks)."""
    rows = []
    for spec in foci:
        parsed = parse_focus(spec)
        warmup = images[np.arange(parsed.warmup) % len(images)] if parsed.warmup else None
        masks = np.ones(images.shape[:3], dtype=bool) if parsed.needs_masks else None
        warmup_masks = None if masks is None or warmup is None else masks[np.arange(len(warmup)) % len(masks)]
        t0 = time.perf_counter()
        fitted = fit_focus(parsed, warmup, warmup_masks, warn=False)
        fit_ms = (time.perf_counter() - t0) * 1000.0
        fitted.apply(images[:1], None if masks is None else masks[:1])
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(len(images)):
                fitted.apply(images[i : i + 1], None if masks is None else masks[i : i + 1])
            runs.append((time.perf_counter() - t0) * 1000.0 / len(images))
        rows.append(
            {
                "focus": parsed.canonical,
                "warmup_frames": 0 if warmup is None else len(warmup),
                "fit_ms": round(fit_ms, 3),
                "ms_per_frame": round(float(np.median(runs)), 3),
            }
        )
    return rows


def mask_iou(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per frame, the intersection over union of two stacks of bool masks (N, H, W) (1 when both are empty)."""
    inter = (found & truth).reshape(len(found), -1).sum(axis=1)
    union = (found | truth).reshape(len(found), -1).sum(axis=1)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def focus_iou(
    focus: str, twin_scene: str, *, n: int = 24, camera_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> dict[str, Any]:
    """The mask IoU of ``focus`` against the renderer's robot mask, on the twin before ``twin_scene``.

    The twin shows ``n`` validation postures (raw, as the ``imitate`` preset shows
    them) through a view shifted by ``camera_offset``.
    """
    from mirror_imitation.experiment.config import ExperimentConfig
    from mirror_imitation.experiment.pipeline import build
    from mirror_imitation.experiment.warmup import render_warmup, twin_warmup_postures

    config = ExperimentConfig.from_preset(
        "imitate", focus=focus, twin_scene=twin_scene, split="validation", n_test=n, camera_offset=camera_offset
    )
    pipe = build(config)
    twin = pipe.twin()
    learner = pipe.learner() if pipe.focus.name == "align" else None
    try:
        fitted = pipe.twin_focus(twin, learner)
        images, truth = render_warmup(twin, pipe.test_sets["heldout"].shown, masks=True)
        _, seen = render_warmup(twin, twin_warmup_postures(config, pipe.codec, WARMUP_FRAMES), masks=True)
    finally:
        twin.close()
        if learner is not None:
            learner.close()
    if truth is None or seen is None:
        raise RuntimeError("the twin's body gave no robot masks (render_with_mask)")
    found = fitted.apply(images, truth).masks
    iou = mask_iou(found, truth)
    moving = truth & ~np.all(seen, axis=0)
    inter = (found & truth).reshape(n, -1).sum(axis=1)
    return {
        "focus": pipe.focus.canonical,
        "twin_scene": twin_scene,
        "camera_offset": list(camera_offset),
        "frames": n,
        "iou": round(float(iou.mean()), 4),
        "iou_moving": round(float(mask_iou(found, moving).mean()), 4),
        "recall": round(float((inter / np.maximum(truth.reshape(n, -1).sum(axis=1), 1)).mean()), 4),
        "precision": round(float((inter / np.maximum(found.reshape(n, -1).sum(axis=1), 1)).mean()), 4),
        "fallback": bool(fitted.fallback),
    }


def iou_table(foci: Sequence[str], scenes: Sequence[str], n: int = 24) -> list[dict[str, Any]]:
    """:func:`focus_iou` for every focus and twin scene."""
    return [focus_iou(focus, scene, n=n) for scene in scenes for focus in foci]


def focus_lines(speed: list[dict[str, Any]], iou: list[dict[str, Any]]) -> list[str]:
    """The foci's rows of the bench table."""
    lines = [
        f"focus   {r['focus']:<44} {r['ms_per_frame']:7.2f} ms/frame (fit {r['fit_ms']:.0f} ms, "
        f"{r['warmup_frames']} frames)"
        for r in speed
    ]
    lines += [
        f"iou     {r['focus']:<44} {r['twin_scene']:<24} IoU {r['iou']:.3f}, moving part {r['iou_moving']:.3f} "
        f"(recall {r['recall']:.3f}, precision {r['precision']:.3f})"
        for r in iou
    ]
    return lines
