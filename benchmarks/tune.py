"""Tune the association on the VALIDATION postures (never on the held-out test postures).

Phase 1's frames do not depend on the memory (the babbling movement is drawn
from the seed alone), and every encoder gives each image the same features
whatever else is in its batch. So the frames of a real run can be rendered and
encoded once, and phase 1 and phase 2 replayed for any rule, d, eps and t in
NumPy: the numbers equal those of ``mirror-imitation run --split validation``
with the same options, as long as phase 1 needs no more than the recorded frames.

    python benchmarks/tune.py --out benchmarks/results/tune.json

Writes every setting's validation NMAE (mean over the phase-1 seeds) as JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import as_postures, nmae_per_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.phase1 import Frame, babbling_postures, observe
from mirror_imitation.experiment.phase1 import replay as replay_frames
from mirror_imitation.experiment.phase2 import TwinSource
from mirror_imitation.experiment.pipeline import load_codec, load_test_sets
from mirror_imitation.perception import make_encoder
from mirror_imitation.perception.pooling import pool_tokens
from mirror_imitation.sim import make_body
from mirror_imitation.sim.scene import Appearance, Camera, parse_color

POOLINGS = ("cls", "mean", "cls+mean", "grid:2", "grid:4")


class AllFeatures:
    """An image encoder whose key is every feature variant side by side (ViT poolings from one pass)."""

    def __init__(self, encoders: dict[str, object]) -> None:
        self.encoders = encoders
        probe = self.variants(np.zeros((1, 224, 224, 3), np.uint8))
        self.slices: dict[str, slice] = {}
        start = 0
        for name, feats in probe.items():
            self.slices[name] = slice(start, start + feats.shape[1])
            start += feats.shape[1]
        self.name, self.dim = "all-features", start

    def variants(self, images: np.ndarray) -> dict[str, np.ndarray]:
        """Every feature variant of a batch of images."""
        out: dict[str, np.ndarray] = {}
        tokens = self.encoders["dinov2-vits14"].tokens(images)  # type: ignore[attr-defined]
        for pooling in POOLINGS:
            out[f"dinov2-vits14[{pooling}]"] = pool_tokens(tokens, pooling).astype(np.float32)
        for name, enc in self.encoders.items():
            if name != "dinov2-vits14":
                out[name] = enc.encode(images)  # type: ignore[attr-defined]
        return out

    def encode(self, images: np.ndarray) -> np.ndarray:
        """All variants concatenated; :attr:`slices` cuts them apart again."""
        return np.concatenate(list(self.variants(images).values()), axis=1)

    def split(self, keys: np.ndarray) -> dict[str, np.ndarray]:
        """The variants of keys made by :meth:`encode`."""
        return {name: keys[:, cut] for name, cut in self.slices.items()}


def collect_frames(
    config: ExperimentConfig, n_frames: int, features: AllFeatures
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The first ``n_frames`` frames of phase 1 for the config's seed (through ``observe``): postures and features."""
    p1 = config.phase1
    codec = load_codec(config)
    body = make_body(config.body.backend, Appearance(), Camera(mirror=p1.mirror))
    stream = babbling_postures(
        body, codec, np.random.default_rng(p1.seed), p1.step_deg, path=p1.path, latent_range=p1.latent_range
    )
    frames = list(observe(body, features, codec, stream, limit=n_frames))
    body.close()
    print(f"  seed {p1.seed}: {len(frames)} frames", file=sys.stderr, flush=True)
    return np.stack([f.posture for f in frames]), features.split(np.stack([f.key for f in frames]))


def collect_twin(config: ExperimentConfig, features: AllFeatures) -> dict[str, dict[str, np.ndarray]]:
    """Features of the twin (a :class:`TwinSource`) showing every validation and showcase posture, per test set."""
    codec = load_codec(config)
    p2 = config.phase2
    twin = make_body(
        config.body.backend,
        Appearance(parse_color(p2.color), parse_color(p2.background)),
        Camera(offset=p2.camera_offset),
    )
    result = {}
    for key, ts in load_test_sets(config, codec).items():
        keys = features.encode(np.stack(list(TwinSource(twin, ts.shown))))
        result[key] = {"target": ts.target, **features.split(keys)}
    twin.close()
    return result


def replay(
    values: np.ndarray, keys: np.ndarray, rule: str, d: float | str, eps: float, t: int
) -> tuple[AssociativeMemory, int]:
    """Phase 1 on recorded frames through the package's per-frame step: the memory and the frames used."""
    memory = AssociativeMemory(keys.shape[1], values.shape[1], rule=rule, d=d, eps=eps, capacity=t)
    frames = (Frame(i, np.zeros(10), v, k) for i, (k, v) in enumerate(zip(keys, values, strict=True)))
    return memory, replay_frames(frames, memory)


def evaluate(memory: AssociativeMemory, codec, queries: np.ndarray, target: np.ndarray) -> float:
    """Phase 2 on recorded twin features: NMAE of G(A(q)) (clamped) against the targets."""
    answers, _ = memory.query(queries)
    return float(nmae_per_posture(as_postures(codec.decode(answers)), target).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/tune.json")
    parser.add_argument("--seeds", default="0,1", help="phase-1 seeds to average over")
    parser.add_argument("--frames", type=int, default=1000, help="frames recorded per seed")
    parser.add_argument("--colors", default="red,blue")
    parser.add_argument("--path", default="joint", help="babbling path: joint or latent")
    parser.add_argument("--latent-range", type=float, default=1.0, help="babbling goals in [-r, r]^2")
    parser.add_argument("--features", default="", help="comma-separated feature names to replay (default all)")
    parser.add_argument(
        "--recording",
        default=str(fileio.cache_dir() / "tune-recording.npz"),
        help="recorded frames and twin features (reused if present)",
    )
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    colors = args.colors.split(",")
    t0 = time.perf_counter()
    features = AllFeatures(
        {
            "dinov2-vits14": make_encoder("dinov2-vits14"),
            "pixels:16": make_encoder("pixels:16"),
            "pixels:32": make_encoder("pixels:32"),
        }
    )
    base = ExperimentConfig.from_preset("paper", split="validation", path=args.path, latent_range=args.latent_range)
    codec = load_codec(base)
    recording = Path(args.recording)
    if recording.is_file():
        with np.load(recording, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    else:
        data = {}
        for s in seeds:
            postures, feats = collect_frames(base.override({"seed": s}), args.frames, features)
            data[f"frames/{s}/postures"] = postures
            data.update({f"frames/{s}/{k}": v for k, v in feats.items()})
        for c in colors:
            for key, arrays in collect_twin(base.override({"color": c}), features).items():
                data.update({f"twin/{c}/{key}/{k}": v for k, v in arrays.items()})
        fileio.write_npz(recording, **data)
    frames = {
        s: (
            data[f"frames/{s}/postures"],
            {
                k.split("/", 2)[2]: v
                for k, v in data.items()
                if k.startswith(f"frames/{s}/") and not k.endswith("/postures")
            },
        )
        for s in seeds
    }
    twins = {
        c: {
            key: {k.split("/", 3)[3]: v for k, v in data.items() if k.startswith(f"twin/{c}/{key}/")}
            for key in ("heldout", "showcase")
        }
        for c in colors
    }
    print(f"recorded in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    feature_names = sorted(next(iter(frames.values()))[1])
    if args.features:
        feature_names = [f for f in feature_names if f in args.features.split(",")]
    grid = {
        "dot": ["sqrt", "1/n", 1.0, 5.0, 50.0],
        "cosine": [0.01, 0.02, 0.05, 0.1],
        "zcosine": [0.01, 0.02, 0.05, 0.1],
        "rbf": ["scale:0.01", "scale:0.03", "scale:0.1"],
    }
    rows = []
    for feat, (rule, ds), eps, t in itertools.product(feature_names, grid.items(), [0.05, 0.1, 0.2], [50, 100, 200]):
        for d in ds:
            per_seed = []
            for s in seeds:
                postures, feats = frames[s]
                keys = feats[feat]
                values = codec.encode(postures)
                dd = d
                if isinstance(d, str) and d.startswith("scale:"):
                    # rbf: d relative to the mean squared distance between frame features
                    sub = keys[:200].astype(np.float64)
                    msd = float(np.mean(((sub[:, None] - sub[None]) ** 2).sum(-1)))
                    dd = float(d.split(":")[1]) * msd
                memory, used = replay(values, keys, rule, dd, eps, t)
                res = {"frames": used, "pairs": len(memory)}
                for c in colors:
                    for key, label in (("heldout", "validation"), ("showcase", "showcase")):
                        res[f"{c}_{label}"] = evaluate(memory, codec, twins[c][key][feat], twins[c][key]["target"])
                per_seed.append(res)
            row = {"features": feat, "rule": rule, "d": d, "eps": eps, "t": t}
            for k in per_seed[0]:
                row[k] = float(np.mean([r[k] for r in per_seed]))
            rows.append(row)
        print(
            f"{feat} {rule} eps={eps} t={t}: best red_validation {min(r['red_validation'] for r in rows if r['features'] == feat and r['rule'] == rule):.2f}",
            file=sys.stderr,
        )
    rows.sort(key=lambda r: r["red_validation"])
    fileio.write_json(
        Path(args.out),
        {"seeds": seeds, "frames_per_seed": args.frames, "seconds": round(time.perf_counter() - t0, 1), "rows": rows},
    )
    for r in rows[:25]:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
