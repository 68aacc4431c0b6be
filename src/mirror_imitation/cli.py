"""The ``mirror-imitation`` command: thin wrappers that parse options and call the library.

Subcommands: ``render``, ``dataset``, ``train-vae``, ``encode``, ``run``.
``mirror-imitation <command> --help`` lists each one's options.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__


def _floats3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres (e.g. 0,0.1,0), got {text!r}")
    return values  # type: ignore[return-value]


def _cmd_render(args: argparse.Namespace) -> None:
    from .body import parse_posture
    from .figures import save_image
    from .robot import Appearance, Camera, Robot, parse_color

    posture = parse_posture(args.posture)
    appearance = Appearance(color=parse_color(args.color), background=parse_color(args.background))
    with Robot(appearance, Camera(offset=args.camera_offset, mirror=args.mirror)) as robot:
        taken = robot.set_posture(posture)
        save_image(args.out, robot.render())
    print(f"wrote {args.out} (posture {', '.join(f'{a:g}' for a in taken)})")


def _cmd_dataset(args: argparse.Namespace) -> None:
    from .babbling import BabblingConfig, build_dataset

    config = BabblingConfig(n=args.n, n_test=args.n_test if args.n_test is not None else args.n // 6, seed=args.seed)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} exists; choose another --out or add --force to replace it")
    data = build_dataset(config, log=print)
    data.save(out)
    s = data.stats
    print(
        f"tried {s['targets_tried']} wrist targets, reached {s['targets_reached']} "
        f"({100 * s['reach_rate']:.1f}%); {len(data.train)} train + {len(data.test)} test postures "
        f"in {s['seconds']:.1f} s -> {out}"
    )


def _cmd_train_vae(args: argparse.Namespace) -> None:
    from .babbling import BabblingConfig, BabblingDataset
    from .vae import VAEConfig, train_vae

    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force:
        raise FileExistsError(f"{out} exists and is not empty; choose another --out or add --force")
    data = BabblingDataset.load(args.postures) if args.postures else None
    knobs = {k: getattr(args, k) for k in ("epochs", "batch_size", "lr", "kl_weight", "noise_std", "cycle_weight", "seed")}
    config = VAEConfig(**{k: v for k, v in knobs.items() if v is not None}, dataset=data.config if data else BabblingConfig())
    m = train_vae(out, config, data=data, log=print)
    print(
        f"test NMAE {m['test_nmae_percent']:.2f}% (8 moving DoF: {m['test_nmae_moving_percent']:.2f}%), "
        f"latent round trip {m['latent_roundtrip']:.4f}, trained in {m['train_seconds']:.1f} s -> {out}"
    )


def _cmd_encode(args: argparse.Namespace) -> None:
    from .perception import load_images, make_encoder

    encoder = make_encoder(args.encoder, pooling=args.pooling)
    images = load_images(args.images, size=224)
    encoder.encode(images[:1])  # warm-up: the first run of a model is slower
    t0 = time.perf_counter()
    features = encoder.encode(images)
    ms = (time.perf_counter() - t0) * 1000 / len(images)
    print(f"encoder {encoder.name}: {features.shape[1]} features per image, {ms:.1f} ms per image over {len(images)} image(s)")


def _cmd_run(args: argparse.Namespace) -> None:
    from .runner import run_from_args

    run_from_args(args)


def _add_run_parser(sub: argparse._SubParsersAction) -> None:
    from .config import add_run_arguments

    p = sub.add_parser("run", help="run the whole experiment: mirror phase, twin phase, NMAE")
    add_run_arguments(p)
    p.set_defaults(func=_cmd_run)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``mirror-imitation`` command."""
    parser = argparse.ArgumentParser(prog="mirror-imitation", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirror-imitation {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render the iCub in a posture to a PNG file")
    p.add_argument("--posture", required=True, help="10 angles in degrees, right arm then left arm: --posture=a1,...,a10 (use = when the first angle is negative)")
    p.add_argument("--color", default="red", help="cover colour: red, blue, green, ..., '#rrggbb' or 'r,g,b'")
    p.add_argument("--background", default="white", help="background colour (same forms as --color)")
    p.add_argument("--camera-offset", type=_floats3, default=(0.0, 0.0, 0.0), help="camera shift x,y,z in metres")
    p.add_argument("--mirror", action="store_true", help="the left-right flipped view of a real mirror")
    p.add_argument("--out", required=True, help="output PNG file")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("dataset", help="build the babbling posture dataset")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--n", type=int, default=60_000, help="number of postures (a multiple of 4)")
    p.add_argument("--n-test", type=int, default=None, help="test split size (default n/6: 10,000 of 60,000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_cmd_dataset)

    p = sub.add_parser("train-vae", help="train the posture VAE and export its encoder and decoder to ONNX")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--postures", default=None, help="a dataset .npz (default: the default dataset, built and cached)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default 10, the paper's)")
    p.add_argument("--batch-size", type=int, default=None, help="batch size (default 32, the paper's)")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 0.005)")
    p.add_argument("--kl-weight", type=float, default=None, help="weight of the KL term")
    p.add_argument("--noise-std", type=float, default=None, help="std of the latent sampling noise")
    p.add_argument("--cycle-weight", type=float, default=None, help="weight of ||H(G(z)) - z||^2 for z in [-1,1]^2")
    p.add_argument("--seed", type=int, default=None, help="training seed (default 0)")
    p.add_argument("--force", action="store_true", help="write into --out even if it is not empty")
    p.set_defaults(func=_cmd_train_vae)

    p = sub.add_parser("encode", help="encode images with an image encoder; print the dimension and speed")
    p.add_argument("images", nargs="+", help="image files (PNG, JPEG, ...)")
    p.add_argument("--encoder", default="dinov2-vits14", help="encoder name (dinov2-vits14, pixels, random-vit, onnx:PATH)")
    p.add_argument("--pooling", default="cls", help="token pooling of ViT encoders (cls, mean, grid:G, cls+mean)")
    p.set_defaults(func=_cmd_encode)

    _add_run_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mirror-imitation`` console script."""
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except (ValueError, FileNotFoundError, FileExistsError, ModuleNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
