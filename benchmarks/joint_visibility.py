"""How much of the image each joint moves: the twin's silhouette swept joint by joint, as `track` sweeps it.

    python benchmarks/joint_visibility.py [--preset imitate-self] [--steps 9]

From the rest posture each moving joint goes alone over its range in ``steps`` values (the
sweep of ``mirror-imitation track``); the twin is rendered through the imitator's camera with the
renderer's robot mask, and for each joint the pixels whose mask changes between neighbouring
steps are counted and divided by the joint's range: the silhouette pixels a degree of that joint
moves. A joint that moves few pixels a degree is hard to see, and a key learned from images
answers it with less of its swing (a smaller tracking slope); one that moved none could not be
seen at all.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, PAPER_RANGES_DEG
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.parts import twin_body
from mirror_imitation.experiment.tracking import sweep
from mirror_imitation.experiment.warmup import render_warmup


def visibility(preset: str, steps: int) -> dict[str, dict[str, float]]:
    """Joint name -> the silhouette pixels it changes along its sweep, a degree, and between the sweep's ends."""
    swept = sweep(steps)
    body = twin_body(ExperimentConfig.from_preset(preset))
    try:
        _, masks = render_warmup(body, swept.postures, True)
    finally:
        body.close()
    assert masks is not None
    out = {}
    for j in MOVING_DOF:
        m = masks[swept.joint == j]
        changed = int(sum(int((m[k] ^ m[k + 1]).sum()) for k in range(len(m) - 1)))
        span = float(PAPER_RANGES_DEG[j, 1] - PAPER_RANGES_DEG[j, 0])
        out[JOINT_NAMES[j]] = {
            "pixels_a_degree": round(changed / span, 1),
            "pixels_changed": changed,
            "ends_differ": int((m[0] ^ m[-1]).sum()),
            "robot_pixels": int(np.asarray(m[0]).sum()),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="imitate-self")
    parser.add_argument("--steps", type=int, default=9)
    args = parser.parse_args()
    print(json.dumps(visibility(args.preset, args.steps), indent=1))


if __name__ == "__main__":
    main()
