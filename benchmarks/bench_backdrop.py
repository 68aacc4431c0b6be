"""Render ms a frame without a backdrop, with a photo pasted in image space, and with it as a wall in the world.

    python benchmarks/bench_backdrop.py --body pybullet-icub --frames 40 --repeats 3

The three bodies render the same random postures, interleaved, in one run; compare the ratios (the machine is shared).
"""

from __future__ import annotations

import argparse
import statistics
import time

from mirror_imitation.apps.bench.runner import random_postures
from mirror_imitation.sim import make_body
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import look, parse_scene

SCENES = {"clean": "clean", "paste": "clean:background=brick,backdrop=paste", "world": "clean:background=brick"}
"""What is timed: the clean scene, the brick photo pasted, the brick photo as a wall."""


def bench_backdrops(body: str, frames: int, repeats: int) -> dict[str, float]:
    """Median ms a frame of each of :data:`SCENES` (mirror camera, 224 pixels)."""
    bodies = {}
    for key, spec in SCENES.items():
        appearance, scene = look(parse_scene(spec))
        bodies[key] = make_body(body, appearance, Camera(mirror=True), scene)
    times: dict[str, list[float]] = {key: [] for key in SCENES}
    try:
        for _ in range(repeats):
            for key, robot in bodies.items():
                for posture in random_postures(frames):
                    robot.set_posture(posture)
                    start = time.perf_counter()
                    robot.render()
                    times[key].append(time.perf_counter() - start)
    finally:
        for robot in bodies.values():
            robot.close()
    return {key: 1000 * statistics.median(t) for key, t in times.items()}


def main() -> None:
    """Print each backdrop's ms a frame and its ratio to the clean scene."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="pybullet-icub")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    ms = bench_backdrops(args.body, args.frames, args.repeats)
    for key, value in ms.items():
        print(f"{args.body} {key:6s} {value:7.1f} ms/frame  x{value / ms['clean']:.2f} of clean")


if __name__ == "__main__":
    main()
