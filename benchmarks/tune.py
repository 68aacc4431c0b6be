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
from mirror_imitation.experiment import babbling_postures, load_codec, mirror_robot, test_sets, twin_robot
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.perception import make_encoder
from mirror_imitation.perception.vit_onnx import pool_tokens

POOLINGS = ("cls", "mean", "cls+mean", "grid:2", "grid:4")


def features_of(images: np.ndarray, encoders: dict[str, object]) -> dict[str, np.ndarray]:
    """Every feature variant of a batch of images: ViT poolings from one pass, plus the other encoders."""
    out: dict[str, np.ndarray] = {}
    vit = encoders["dinov2-vits14"]
    tokens = vit.tokens(images)  # type: ignore[attr-defined]
    for pooling in POOLINGS:
        out[f"dinov2-vits14[{pooling}]"] = pool_tokens(tokens, pooling).astype(np.float32)
    for name, enc in encoders.items():
        if name != "dinov2-vits14":
            out[name] = enc.encode(images)  # type: ignore[attr-defined]
    return out


def collect_frames(
    config: ExperimentConfig, n_frames: int, encoders: dict[str, object]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The first ``n_frames`` frames of phase 1 for ``config.seed``: postures and features."""
    codec = load_codec(config)
    robot = mirror_robot(config)
    stream = babbling_postures(
        robot,
        codec,
        np.random.default_rng(config.seed),
        config.step_deg,
        path=config.path,
        latent_range=config.latent_range,
    )
    postures, feats = [], {}
    while len(postures) < n_frames:
        chunk, images = [], []
        for p in stream:
            chunk.append(p)
            images.append(robot.render())
            if len(chunk) == 8:
                break
        postures.extend(chunk)
        for k, v in features_of(np.stack(images), encoders).items():
            feats.setdefault(k, []).append(v)
        print(f"  seed {config.seed}: {len(postures)} frames", file=sys.stderr, flush=True)
    return np.stack(postures), {k: np.concatenate(v) for k, v in feats.items()}


def collect_twin(config: ExperimentConfig, encoders: dict[str, object]) -> dict[str, dict[str, np.ndarray]]:
    """Features of the twin showing every validation and showcase posture, per test set."""
    codec = load_codec(config)
    twin = twin_robot(config)
    sets = test_sets(config, codec)
    result = {}
    for key, ts in sets.items():
        images = []
        for p in ts.shown:
            twin.set_posture(p)
            images.append(twin.render())
        feats = {}
        for i in range(0, len(images), 8):
            for k, v in features_of(np.stack(images[i : i + 8]), encoders).items():
                feats.setdefault(k, []).append(v)
        result[key] = {"target": ts.target, **{k: np.concatenate(v) for k, v in feats.items()}}
    return result


def replay(
    values: np.ndarray, keys: np.ndarray, rule: str, d: float | str, eps: float, t: int
) -> tuple[AssociativeMemory, int]:
    """Phase 1 on recorded frames: the memory after t pairs (or all frames) and the frames used."""
    memory = AssociativeMemory(keys.shape[1], 2, rule=rule, d=d, eps=eps, capacity=t)
    for i, (k, v) in enumerate(zip(keys, values, strict=False)):
        memory.offer(k, v)
        if memory.full:
            return memory, i + 1
    return memory, len(keys)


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
    encoders = {
        "dinov2-vits14": make_encoder("dinov2-vits14"),
        "pixels:16": make_encoder("pixels:16"),
        "pixels:32": make_encoder("pixels:32"),
    }
    base = ExperimentConfig.from_preset("paper", split="validation", path=args.path, latent_range=args.latent_range)
    codec = load_codec(base)
    recording = Path(args.recording)
    if recording.is_file():
        with np.load(recording, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    else:
        data = {}
        for s in seeds:
            postures, feats = collect_frames(base.with_(seed=s), args.frames, encoders)
            data[f"frames/{s}/postures"] = postures
            data.update({f"frames/{s}/{k}": v for k, v in feats.items()})
        for c in colors:
            for key, arrays in collect_twin(base.with_(color=c), encoders).items():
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
