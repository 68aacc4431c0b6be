"""What a self-model costs and learns: N self-images (``imitate``'s focus), then its training, not cached.

Usage: ``python benchmarks/bench_selftrain.py [--frames 1000] [--epochs 3] [--augment none] [--body mujoco-icub]``
(more ``--self-*`` settings through ``--set key=value``, flat names such as ``self_batch=128``). The
self-images come from the key cache when they are there. Prints one JSON line: the frames and movements,
the seconds of the self-images and of training, the train and held-out errors (NMAE% over the moving
joints, both arms and per arm) and the fitted model's ms a frame with onnxruntime.
"""

from __future__ import annotations

import argparse
import json
import time

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build
from mirror_imitation.perception.selfmodel_cache import load_or_train, ms_per_frame


def measure(body: str, frames: int, epochs: int, augment: str, extra: dict[str, object]) -> dict[str, object]:
    """One measurement (training is not cached, so it always runs)."""
    config = ExperimentConfig.from_preset(
        "imitate",
        body=body,
        encoder="selfmodel:embed",
        self_frames=frames,
        self_epochs=epochs,
        self_augment=augment,
        **extra,
    )
    pipe = build(config)
    learner = pipe.learner()
    try:
        t0 = time.perf_counter()
        images = pipe.self_images(learner)
        images_s = time.perf_counter() - t0
    finally:
        learner.close()
    t0 = time.perf_counter()
    model = load_or_train(images, config.selfmodel, cache=False)
    info = model.info
    return {
        "body": body,
        "frames": len(images),
        "movements": int(images.movement.max() + 1),
        "seconds_selfimages": round(images_s, 1),
        "seconds_training": round(time.perf_counter() - t0, 1),
        "settings": info["settings"],
        "train_nmae_percent": info["train_nmae_percent"],
        "heldout_nmae_percent": info["heldout_nmae_percent"],
        "per_arm": info["per_arm"],
        "ms_per_frame": round(ms_per_frame(model), 3),
    }


def _value(text: str) -> object:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--augment", default="none")
    parser.add_argument("--body", default="mujoco-icub")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    extra = {k: _value(v) for k, _, v in (item.partition("=") for item in args.set)}
    print(json.dumps(measure(args.body, args.frames, args.epochs, args.augment, extra)), flush=True)


if __name__ == "__main__":
    main()
