"""Self-images a second for each body: babble, render, focus and cut N frames (``imitate``'s focus), no cache.

Usage: ``python benchmarks/bench_selfimages.py [--frames 200] [--workers 0 2] [--bodies pybullet-icub mujoco-icub]``.
Prints one JSON line per (body, workers): the frames, the seconds and frames per second (the focus's
warm-up is fitted before the clock starts).
"""

from __future__ import annotations

import argparse
import json
import time

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.overlap import RenderWorkers
from mirror_imitation.experiment.pipeline import build


def measure(body: str, frames: int, workers: int, resolution: int) -> dict[str, object]:
    """One measurement: ``frames`` self-images of ``body`` rendered here (0) or by ``workers`` processes."""
    config = ExperimentConfig.from_preset("imitate", body=body, self_frames=frames, self_res=resolution)
    pipe = build(config)
    learner = pipe.learner()
    try:
        pipe.learner_focus(learner)
        pool = RenderWorkers(workers, body) if workers else None
        try:
            if pool is not None:
                pool.view_of(learner)
                pool.wait()
            t0 = time.perf_counter()
            images = pipe.self_images(learner, pool or 0, cache=False)
            seconds = time.perf_counter() - t0
        finally:
            if pool is not None:
                pool.close()
    finally:
        learner.close()
    return {
        "body": body,
        "workers": workers,
        "frames": len(images),
        "resolution": resolution,
        "seconds": round(seconds, 2),
        "frames_per_second": round(len(images) / seconds, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--bodies", nargs="+", default=["pybullet-icub", "mujoco-icub"])
    args = parser.parse_args()
    for body in args.bodies:
        for workers in args.workers:
            print(json.dumps(measure(body, args.frames, workers, args.resolution)), flush=True)


if __name__ == "__main__":
    main()
