"""The tool commands: ``render``, ``dataset``, ``train-vae``, ``encode`` and ``bench``."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from mirror_imitation import fileio
from mirror_imitation.cli.options import floats3


def _cmd_render(args: argparse.Namespace) -> None:
    from mirror_imitation.core.joints import parse_posture
    from mirror_imitation.figures import IMAGE_FORMATS, save_image
    from mirror_imitation.sim import make_body
    from mirror_imitation.sim.camera import Camera
    from mirror_imitation.sim.scene import TWIN_BACKGROUND, TWIN_COLOR, parse_scene, twin_look

    scene = parse_scene(args.scene)
    color, background = args.color or TWIN_COLOR, args.background or TWIN_BACKGROUND
    appearance, scene = twin_look(scene, color, background)
    scene.check_files()
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name an image file such as {out / 'robot.png'}")
    if out.suffix.lower() not in IMAGE_FORMATS:
        raise ValueError(f"--out {out}: name the image file with one of {', '.join(sorted(IMAGE_FORMATS))}")
    fileio.check_out_file(out, "--out")
    posture = parse_posture(args.posture)
    robot = make_body(args.body, appearance, Camera(offset=args.camera_offset, mirror=args.mirror), scene)
    try:
        taken = robot.set_posture(posture)
        image = robot.render()
    finally:
        robot.close()
    from mirror_imitation.sim import background_fraction

    if background_fraction(image, appearance) == 1.0:
        logging.getLogger(__name__).warning(
            "the robot is not in view (camera offset %s): the image is only background", args.camera_offset
        )
    save_image(out, image)
    print(f"wrote {out} (posture {', '.join(f'{a:g}' for a in taken)})")


def _check_writable(folder: Path) -> None:
    """Refuse an ``--out`` whose folder cannot be written, before any work."""
    from mirror_imitation.fileio import writable

    if not writable(folder):
        raise PermissionError(f"cannot write into {folder} (read-only or not yours); choose another --out")


def _cmd_dataset(args: argparse.Namespace) -> None:
    from mirror_imitation.posture.babbling import BabblingConfig, build_dataset

    config = BabblingConfig(n=args.n, n_test=args.n_test if args.n_test is not None else args.n // 6, seed=args.seed)
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name a .npz file")
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} exists; choose another --out or add --force to replace it")
    _check_writable(out.parent)
    data = build_dataset(config, log=print)
    data.save(out)
    s = data.stats
    print(
        f"tried {s['targets_tried']} wrist targets, reached {s['targets_reached']} "
        f"({100 * s['reach_rate']:.1f}%); {len(data.train)} train + {len(data.test)} test postures "
        f"in {s['seconds']:.1f} s -> {out}"
    )


def _cmd_train_vae(args: argparse.Namespace) -> None:
    from mirror_imitation.posture.babbling import BabblingConfig, BabblingDataset
    from mirror_imitation.posture.vae import VAEConfig, train_vae

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} is a file, not a folder; choose another --out")
    if out.exists() and any(out.iterdir()) and not args.force:
        raise FileExistsError(f"{out} exists and is not empty; choose another --out or add --force")
    _check_writable(out)
    data = BabblingDataset.load(args.postures) if args.postures else None
    names = ("epochs", "batch_size", "lr", "kl_weight", "noise_std", "cycle_weight", "seed", "latent_dim", "hidden")
    knobs = {k: getattr(args, k) for k in names}
    knobs["per_arm"] = args.per_arm or None
    config = VAEConfig(
        **{k: v for k, v in knobs.items() if v is not None}, dataset=data.config if data else BabblingConfig()
    )
    m = train_vae(out, config, data=data, log=print)
    print(
        f"test NMAE {m['test_nmae_percent']:.2f}% (8 moving DoF: {m['test_nmae_moving_percent']:.2f}%), "
        f"latent round trip {m['latent_roundtrip']:.4f}, trained in {m['train_seconds']:.1f} s -> {out}"
    )


def _cmd_encode(args: argparse.Namespace) -> None:
    from mirror_imitation.perception import load_images, make_encoder

    encoder = make_encoder(args.encoder, pooling=args.pooling)
    images = load_images(args.images, size=224)
    encoder.encode(images[:1])  # warm-up: the first run of a model is slower
    t0 = time.perf_counter()
    features = encoder.encode(images)
    ms = (time.perf_counter() - t0) * 1000 / len(images)
    print(
        f"encoder {encoder.name}: {features.shape[1]} features per image, {ms:.1f} ms per image over {len(images)} image(s)"
    )


def _cmd_bench(args: argparse.Namespace) -> None:
    from mirror_imitation.apps.bench import BenchConfig, options_from_lists, run_bench, table, write_bench
    from mirror_imitation.experiment.presets import PRESETS

    lists = {k: getattr(args, k) for k in ("bodies", "encoders", "batch_sizes", "workers", "rules")}
    names = ("frames", "twin_postures", "repeats", "images", "t", "run_workers")
    numbers: dict[str, object] = {k: getattr(args, k) for k in names if getattr(args, k) is not None}
    numbers |= {k: tuple(getattr(args, k)) for k in ("foci", "focus_iou") if getattr(args, k) is not None}
    run: dict[str, object] = {}
    if args.run_preset is not None:
        if args.run_preset != "none" and args.run_preset not in PRESETS:
            raise ValueError(
                f"--run-preset {args.run_preset!r} is no preset; choose one of {', '.join(PRESETS)} or none"
            )
        run["run_preset"] = None if args.run_preset == "none" else args.run_preset
    if args.run_n_test is not None:
        run["run_overrides"] = {"n_test": args.run_n_test}
    config = BenchConfig(
        **options_from_lists(lists),
        **numbers,
        **run,  # type: ignore[arg-type]
        **({"pooling": args.pooling} if args.pooling else {}),
    )
    out = fileio.check_out_file(args.out, "--out")  # before the bench, not after it
    result = run_bench(config, log=None if args.quiet else lambda msg: print(msg, file=sys.stderr))
    write_bench(result, out)
    print(table(result))
    print(f"wrote {out}")


def add_commands(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add the tool commands to the subcommands ``sub``."""
    p = sub.add_parser("render", parents=parents, help="render the iCub in a posture to an image file")
    p.add_argument("--posture", required=True, help="10 angles in degrees, right arm then left arm: a1,...,a10")
    p.add_argument("--color", default=None, help="cover colour: red (default), blue, green, ..., '#rrggbb' or 'r,g,b'")
    p.add_argument(
        "--background", default=None, help="background: a colour (white), a photo (brick, grass, ...) or an image file"
    )
    p.add_argument("--scene", default="clean", help="scene: clean (default), room, outdoor, ... [:key=value,...]")
    p.add_argument("--camera-offset", type=floats3, default=(0.0, 0.0, 0.0), help="camera shift x,y,z in metres")
    p.add_argument("--mirror", action="store_true", help="the left-right flipped view of a real mirror")
    p.add_argument("--body", default="pybullet-icub", help="body backend")
    p.add_argument("--out", required=True, help="output image file (.png, .jpg, ...)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("dataset", parents=parents, help="build the babbling posture dataset")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--n", type=int, default=60_000, help="number of postures (a multiple of 4)")
    p.add_argument("--n-test", type=int, default=None, help="test split size (default n/6: 10,000 of 60,000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_cmd_dataset)

    p = sub.add_parser(
        "train-vae", parents=parents, help="train the posture VAE and export its encoder and decoder to ONNX"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--postures", default=None, help="a dataset .npz (default: the default dataset, built and cached)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (default 10, the paper's)")
    p.add_argument("--batch-size", type=int, default=None, help="batch size (default 32, the paper's)")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 0.005)")
    p.add_argument("--kl-weight", type=float, default=None, help="weight of the KL term")
    p.add_argument("--noise-std", type=float, default=None, help="std of the latent sampling noise")
    p.add_argument("--cycle-weight", type=float, default=None, help="weight of ||H(G(z)) - z||^2 for z in [-1,1]^2")
    p.add_argument("--seed", type=int, default=None, help="training seed (default 0)")
    p.add_argument(
        "--latent-dim", type=int, default=None, help="k, the latent dimension, 1-10 (default 2, the paper's)"
    )
    p.add_argument("--hidden", type=int, default=None, help="width of the hidden layer (default 6, the paper's)")
    p.add_argument(
        "--per-arm", action="store_true", help="one VAE of one arm shared by both arms: k/2 latent features each"
    )
    p.add_argument("--force", action="store_true", help="write into --out even if it is not empty")
    p.set_defaults(func=_cmd_train_vae)

    p = sub.add_parser(
        "encode", parents=parents, help="encode images with an image encoder; print the dimension and speed"
    )
    p.add_argument("images", nargs="+", help="image files (PNG, JPEG, ...)")
    p.add_argument(
        "--encoder", default="dinov2-vits14", help="encoder name (dinov2-vits14, pixels, random-vit, onnx:PATH)"
    )
    p.add_argument("--pooling", default="cls", help="token pooling of ViT encoders (cls, mean, grid:G, cls+mean)")
    p.set_defaults(func=_cmd_encode)

    p = sub.add_parser(
        "bench",
        parents=parents,
        help="time every stage (render, encode, phase 1, phase 2, a whole run) against the compute limit, to JSON",
    )
    p.add_argument("--out", default="bench.json", help="output JSON file (default bench.json)")
    p.add_argument("--bodies", default=None, help="body backends, comma-separated (default: every installed one)")
    p.add_argument(
        "--foci", nargs="+", default=None, help="foci to time, space-separated (default none motion align saliency)"
    )
    p.add_argument(
        "--focus-iou",
        nargs="+",
        default=None,
        metavar="SCENE",
        help="also measure each focus's mask IoU against the renderer's mask on the twin before these scenes",
    )
    p.add_argument(
        "--encoders",
        default=None,
        help="encoders, comma-separated (default: every registered one without an argument, and the presets')",
    )
    p.add_argument("--pooling", default=None, help="ViT pooling of the encoders (default cls)")
    p.add_argument("--batch-sizes", default=None, help="encoder batch sizes, comma-separated (default 1,8)")
    p.add_argument(
        "--workers", default=None, help="render worker counts of phases 1 and 2, comma-separated (default 0,1)"
    )
    p.add_argument("--rules", default=None, help="association rules to time a query of (default dot,cosine)")
    p.add_argument("--frames", type=int, default=None, help="phase-1 frames per measurement (default 48)")
    p.add_argument("--twin-postures", type=int, default=None, help="phase-2 postures per measurement (default 24)")
    p.add_argument("--images", type=int, default=None, help="images (and postures) per stage measurement (default 8)")
    p.add_argument("--repeats", type=int, default=None, help="interleaved rounds; the median is kept (default 3)")
    p.add_argument("--t", type=int, default=None, help="pairs in the memory when a query is timed (default 100)")
    p.add_argument(
        "--run-preset", default=None, help="the preset of the whole run measured (default paper; none: no run)"
    )
    p.add_argument("--run-n-test", type=int, default=None, help="held-out postures of that run (default: the preset's)")
    p.add_argument("--run-workers", type=int, default=None, help="render workers of that run (default 1)")
    p.set_defaults(func=_cmd_bench)
