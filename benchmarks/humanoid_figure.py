"""The human-shaped twin beside the iCub: the figure of docs/humanoid.md and the numbers of its fit.

It renders ``pybullet-icub`` and ``mujoco-humanoid`` in the same six postures
(the camera each body frames itself with, white background) into
``docs/humanoid.png``, and measures over 200 random postures (uniform in the
paper's ranges of the 8 moving joints) the fit error with the shoulders as
ball joints (the backend's fit) and within the model's own shoulder limits,
the time of a fit, each body's render time and the share of the image its
figure fills; the numbers go to ``results/humanoid.json``.

Usage (from the repository root; needs the extra humanoid):
    PYTHONPATH=src python benchmarks/humanoid_figure.py [--figure PATH] [--out PATH]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.core.joints import MOVING_DOF, PAPER_RANGES_DEG
from mirror_imitation.figures import new_figure, save_figure_png
from mirror_imitation.fileio import write_json
from mirror_imitation.sim import make_body
from mirror_imitation.sim.humanoid_fit import FIT_BOUND_DEG, fit_postures
from mirror_imitation.sim.mujoco_humanoid import geometry

ROOT = Path(__file__).resolve().parents[1]
POSTURES: dict[str, list[float]] = {
    "rest": [-30, 30, 0, 45, 0, -30, 30, 0, 45, 0],
    "T-pose": [0, 90, 0, 15.385, 0, 0, 90, 0, 15.385, 0],
    "elbows bent up": [-90, 90, 20, 90, 0, -90, 90, 20, 90, 0],
    "right hand up": [-90, 20, 0, 100, 0, -30, 30, 0, 45, 0],
    "both forward": [-80, 20, 0, 20, 0, -80, 20, 0, 20, 0],
    "asymmetric": [-20, 120, 40, 60, 0, -60, 10, -30, 100, 0],
}
"""The figure's postures (degrees, paper order: right arm, then left arm)."""
BODIES = ("pybullet-icub", "mujoco-humanoid")


def random_postures(n: int, seed: int = 0) -> np.ndarray:
    """``n`` postures uniform in the paper's ranges of the moving joints (the wrists at 0)."""
    out = np.zeros((n, 10))
    lo, hi = PAPER_RANGES_DEG[MOVING_DOF, 0], PAPER_RANGES_DEG[MOVING_DOF, 1]
    out[:, MOVING_DOF] = np.random.default_rng(seed).uniform(lo, hi, size=(n, len(MOVING_DOF)))
    return out


def figure(path: Path) -> None:
    """Both bodies in each posture of :data:`POSTURES`, the iCub above, the humanoid below."""
    images: dict[str, list[np.ndarray]] = {}
    errors = []
    for name in BODIES:
        body = make_body(name)
        try:
            images[name] = []
            for posture in POSTURES.values():
                body.set_posture(posture)
                images[name].append(body.render())
                errors.append(getattr(body, "fit_error", None))
        finally:
            body.close()
    n = len(POSTURES)
    fig = new_figure((1.9 * n, 3.7))
    axes = fig.subplots(2, n, squeeze=False)
    for j, title in enumerate(POSTURES):
        for i, name in enumerate(BODIES):
            ax = axes[i, j]
            ax.imshow(images[name][j][: int(0.8 * len(images[name][j]))])
            ax.set_xticks([])
            ax.set_yticks([])
        axes[0, j].set_title(title, fontsize=9)
        axes[1, j].set_xlabel(f"fit error {errors[n + j]:.2f} deg", fontsize=8)
    axes[0, 0].set_ylabel("iCub", fontsize=9)
    axes[1, 0].set_ylabel("humanoid", fontsize=9)
    fig.suptitle("The same postures on the iCub and on the CMU humanoid (its arms fitted to the iCub's)", fontsize=10)
    save_figure_png(fig, path)


def measure(n: int = 200) -> dict[str, Any]:
    """The fit errors (degrees) with and without the shoulder limits, fit and render ms, figure shares."""
    postures = random_postures(n)
    arms = geometry()[0]
    out: dict[str, Any] = {"postures": n, "bound_deg": FIT_BOUND_DEG}
    for key, limits in (("fit", False), ("fit_within_shoulder_limits", True)):
        t0 = time.perf_counter()
        errors = fit_postures(arms, postures, limits)[1]
        out[key] = {
            "median_deg": round(float(np.median(errors)), 4),
            "p90_deg": round(float(np.percentile(errors, 90)), 4),
            "max_deg": round(float(errors.max()), 4),
            "over_bound": round(float(np.mean(errors > FIT_BOUND_DEG)), 4),
            "ms_per_posture_batched": round((time.perf_counter() - t0) / n * 1000, 3),
        }
    t0 = time.perf_counter()
    for posture in postures[:50]:
        fit_postures(arms, posture)
    out["fit"]["ms_per_posture_alone"] = round((time.perf_counter() - t0) / 50 * 1000, 3)
    for name in BODIES:
        body = make_body(name)
        try:
            body.set_posture(postures[0])
            body.render()  # the first frame compiles shaders
            t0 = time.perf_counter()
            for posture in postures[:30]:
                body.set_posture(posture)
                body.render()
            ms = (time.perf_counter() - t0) / 30 * 1000
            shares = []
            for posture in postures[:30]:
                body.set_posture(posture)
                shares.append(float(body.render_with_mask()[1].mean()))
        finally:
            body.close()
        out[name] = {
            "ms_per_frame": round(ms, 2),
            "figure_share": np.percentile(shares, [10, 50, 90]).round(3).tolist(),
        }
    out["scale"] = round(geometry()[1].scale, 4)
    return out


def main() -> None:
    """Make the figure and write the measurements."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--figure", type=Path, default=ROOT / "docs" / "humanoid.png")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "humanoid.json")
    args = parser.parse_args()
    figure(args.figure)
    result = measure()
    write_json(args.out, result)
    print(result)
    print(f"wrote {args.figure} and {args.out}")


if __name__ == "__main__":
    main()
