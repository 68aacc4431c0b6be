"""Does a second eye pay? The answers of runs through different eyes, averaged, against one eye's.

    mirror-imitation run --preset imitate-self --split validation --n-test 100 --seed 0 --out C
    mirror-imitation run --preset imitate-self --split validation --n-test 100 --seed 0 --eye -0.034 --out L
    mirror-imitation run --preset imitate-self --split validation --n-test 100 --seed 0 --eye 0.034 --out R
    mirror-imitation run --preset imitate-self --split validation --n-test 100 --seed 0 --self-train-seed 1 --out C1
    python benchmarks/both_eyes.py one=C left=L right=R "two eyes=L,R" "one eye, two nets=C,C1"

Each argument is ``label=RUN[,RUN...]``: the postures the imitator took in the runs named (their
held-out set, which must show the same postures) are averaged joint by joint, and the average is
scored as a run scores its answers (raw NMAE over the 10 DoF against what the twin showed), with
each moving joint's mean error in degrees. Two eyes are late fusion: one self-model per eye, their
joints averaged; a second network through the *same* eye (another training seed) is the control
that tells the second eye's view from the mere averaging of two networks.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, nmae_per_posture


def held_out(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """A run folder's held-out postures: what the imitator took (N, 10) and what the twin showed (N, 10)."""
    with np.load(run / "phase2.npz") as data:
        return np.asarray(data["heldout.taken"], np.float64), np.asarray(data["heldout.raw"], np.float64)


def fused(runs: list[Path]) -> dict[str, object]:
    """The raw NMAE (%) of the runs' taken postures averaged, and each moving joint's mean error (degrees)."""
    taken, shown = zip(*(held_out(r) for r in runs), strict=True)
    for other in shown[1:]:
        if other.shape != shown[0].shape or not np.allclose(other, shown[0]):
            raise ValueError(f"the runs {', '.join(map(str, runs))} did not show the same held-out postures")
    mean = np.mean(taken, axis=0)
    errors = np.abs(mean - shown[0]).mean(axis=0)
    return {
        "runs": [str(r) for r in runs],
        "nmae_raw_percent": round(float(nmae_per_posture(mean, shown[0]).mean()), 3),
        "joint_error_deg": {JOINT_NAMES[j]: round(float(errors[j]), 2) for j in MOVING_DOF},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("groups", nargs="+", help="label=RUN[,RUN...]: runs whose answers are averaged")
    args = parser.parse_args()
    for group in args.groups:
        label, _, runs = group.partition("=")
        if not runs:
            parser.error(f"a group is label=RUN[,RUN...], got {group!r}")
        print(json.dumps({"label": label, **fused([Path(r) for r in runs.split(",")])}))


if __name__ == "__main__":
    main()
