"""How differently the two streams' foci cut the same posture: the mirror-twin gap of a focused key.

    python benchmarks/focus_gap.py --focus align --n 40
    python benchmarks/focus_gap.py --focus align:pool=100 --n 40

The twin shows K held-out postures of the validation split; the learner, at the mirror, takes
each one's target (what it should answer). Each stream is focused by the focus fitted to its
own warm-up (as a run fits them), and the two focused images of every posture are compared:
the share of pixels that one focus kept and the other did not (``xor``), each stream's share of
the robot's pixels kept (``body``, the renderer's mask) and the share of its kept pixels that
are not the robot (``ghost``: where the warm-up's median held an arm that has moved away).
A key learned on the mirror's images meets the twin's, so ``xor`` is the gap it must bridge.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build
from mirror_imitation.experiment.warmup import render_warmup


def focus_gap(preset: str, focus: str, n: int, seed: int) -> dict[str, float]:
    """The gap's numbers (see the module's docstring) for ``preset`` with ``focus``, K = ``n`` postures."""
    config = ExperimentConfig.from_preset(preset, focus=focus, split="validation", n_test=n, seed=seed)
    pipe = build(config)
    learner, twin = pipe.learner(), pipe.twin()
    try:
        mirror_focus, twin_focus = pipe.learner_focus(learner), pipe.twin_focus(twin, learner)
        shown = pipe.test_sets[pipe.test_sets.main]
        twin_images, twin_masks = render_warmup(twin, shown.shown, True)
        own_images, own_masks = render_warmup(learner, shown.target, True)
    finally:
        learner.close()
        twin.close()
    kept_twin = twin_focus.apply(twin_images, twin_masks).masks
    kept_own = mirror_focus.apply(own_images, own_masks).masks
    assert twin_masks is not None and own_masks is not None

    def body(kept: np.ndarray, robot: np.ndarray) -> float:
        return float((kept & robot).sum() / max(1, robot.sum()))

    def ghost(kept: np.ndarray, robot: np.ndarray) -> float:
        return float((kept & ~robot).sum() / max(1, kept.sum()))

    return {
        "focus": config.perception.focus,
        "postures": n,
        "xor": round(float((kept_twin ^ kept_own).mean()), 5),
        "kept_mirror": round(float(kept_own.mean()), 5),
        "kept_twin": round(float(kept_twin.mean()), 5),
        "body_mirror": round(body(kept_own, own_masks), 4),
        "body_twin": round(body(kept_twin, twin_masks), 4),
        "ghost_mirror": round(ghost(kept_own, own_masks), 4),
        "ghost_twin": round(ghost(kept_twin, twin_masks), 4),
    }


def main() -> None:
    """Print the gap of one focus as one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="imitate")
    parser.add_argument("--focus", default="align")
    parser.add_argument("--n", type=int, default=40, help="validation postures the twin shows")
    parser.add_argument("--seed", type=int, default=0, help="phase-1 seed (the learner's warm-up)")
    args = parser.parse_args()
    print(json.dumps(focus_gap(args.preset, args.focus, args.n, args.seed)))


if __name__ == "__main__":
    main()
