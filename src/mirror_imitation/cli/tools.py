"""The tool commands: ``render``, ``dataset``, ``train-vae``, ``encode``, ``bench`` and ``export``.

Every option is a knob: of a command's own settings here (:class:`RenderOptions`,
:class:`DatasetOptions`, :class:`TrainVaeFiles`, :class:`EncodeOptions`, :class:`BenchFile`),
of :class:`~mirror_imitation.posture.vae.VAEConfig` and of :class:`~mirror_imitation.apps.bench.config.BenchConfig`.
A default another setting already has is taken from it (:func:`~mirror_imitation.knobs.default_of`).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from mirror_imitation import fileio
from mirror_imitation.cli.options import add_options, build_from
from mirror_imitation.experiment.config import BodyConfig, PerceptionConfig, Phase2Config
from mirror_imitation.knobs import default_of, knob, parse_floats3
from mirror_imitation.posture.babbling import BabblingConfig
from mirror_imitation.sim.scene import TWIN_BACKGROUND, TWIN_COLOR


@dataclass(frozen=True)
class RenderOptions:
    """What ``render`` draws: the posture, the look, the view and the file."""

    posture: str = field(
        default="",
        metadata=knob("--posture", help="10 angles in degrees, right arm then left arm: a1,...,a10", required=True),
    )
    color: str = field(
        default=TWIN_COLOR, metadata=knob("--color", help="cover colour: red, blue, green, ..., '#rrggbb' or 'r,g,b'")
    )
    background: str = field(
        default=TWIN_BACKGROUND,
        metadata=knob("--background", help="background: a colour, a photo (brick, grass, ...) or an image file"),
    )
    scene: str = field(
        default=default_of(Phase2Config, "scene"),
        metadata=knob("--scene", help="scene: clean, room, outdoor, ... [:key=value,...]", option_default=True),
    )
    camera_offset: tuple[float, float, float] = field(
        default=default_of(Phase2Config, "camera_offset"),
        metadata=knob(
            "--camera-offset",
            help="camera shift x,y,z in metres",
            parse=parse_floats3,
            metavar="X,Y,Z",
            option_default=True,
        ),
    )
    mirror: bool = field(
        default=False,
        metadata=knob("--mirror", help="the left-right flipped view of a real mirror", option_default=True),
    )
    body: str = field(
        default=default_of(BodyConfig, "backend"),
        metadata=knob("--body", help="body backend", option_default=True),
    )
    out: str = field(default="", metadata=knob("--out", help="output image file (.png, .jpg, ...)", required=True))
    force: bool = field(default=False, metadata=knob("--force", help="replace --out if it exists", option_default=True))


@dataclass(frozen=True)
class DatasetOptions:
    """What ``dataset`` builds and where it writes it."""

    out: str = field(default="", metadata=knob("--out", help="output .npz file", required=True))
    n: int = field(
        default=default_of(BabblingConfig, "n"),
        metadata=knob("--n", help="number of postures (a multiple of 4)", option_default=True),
    )
    n_test: int | None = field(
        default=None, metadata=knob("--n-test", help="test split size", unset="n/6: 10,000 of 60,000")
    )
    seed: int = field(
        default=default_of(BabblingConfig, "seed"),
        metadata=knob("--seed", help="seed of the babbling dataset", option_default=True),
    )
    force: bool = field(default=False, metadata=knob("--force", help="replace --out if it exists", option_default=True))


@dataclass(frozen=True)
class TrainVaeFiles:
    """The files of ``train-vae``: the folder it writes and the dataset it reads."""

    out: str = field(default="", metadata=knob("--out", help="output folder", required=True))
    postures: str | None = field(
        default=None,
        metadata=knob("--postures", help="a dataset .npz", unset="the default dataset, built and cached"),
    )
    force: bool = field(
        default=False, metadata=knob("--force", help="write into --out even if it is not empty", option_default=True)
    )


@dataclass(frozen=True)
class EncodeOptions:
    """The images ``encode`` reads and the encoder it times."""

    images: tuple[str, ...] = field(
        default=(), metadata=knob("images", help="image files (PNG, JPEG, ...)", nargs="+", required=True)
    )
    encoder: str = field(
        default=default_of(PerceptionConfig, "encoder"),
        metadata=knob(
            "--encoder", help="encoder name (dinov2-vits14, pixels, random-vit, onnx:PATH)", option_default=True
        ),
    )
    pooling: str = field(
        default=default_of(PerceptionConfig, "pooling"),
        metadata=knob(
            "--pooling",
            help="token pooling of ViT encoders (cls, mean, grid:G, cls+mean, body, bodygrid:G)",
            option_default=True,
        ),
    )


@dataclass(frozen=True)
class BenchFile:
    """Where ``bench`` writes its JSON."""

    out: str = field(default="bench.json", metadata=knob("--out", help="output JSON file", option_default=True))
    force: bool = field(default=False, metadata=knob("--force", help="replace --out if it exists", option_default=True))


def _cmd_render(args: argparse.Namespace) -> None:
    from mirror_imitation.core.joints import parse_posture
    from mirror_imitation.figures import IMAGE_FORMATS, save_image
    from mirror_imitation.sim import make_body
    from mirror_imitation.sim.camera import Camera
    from mirror_imitation.sim.scene import parse_scene, twin_look

    options: RenderOptions = build_from(args, RenderOptions, "render")
    scene = parse_scene(options.scene)
    appearance, scene = twin_look(scene, options.color, options.background)
    scene.check_files()
    out = Path(options.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name an image file such as {out / 'robot.png'}")
    if out.suffix.lower() not in IMAGE_FORMATS:
        raise ValueError(f"--out {out}: name the image file with one of {', '.join(sorted(IMAGE_FORMATS))}")
    fileio.check_out_file(out, "--out")
    _refuse_existing(out, options.force)
    posture = parse_posture(options.posture)
    robot = make_body(options.body, appearance, Camera(offset=options.camera_offset, mirror=options.mirror), scene)
    try:
        taken = robot.set_posture(posture)
        image = robot.render()
    finally:
        robot.close()
    from mirror_imitation.sim import background_fraction

    if background_fraction(image, appearance) == 1.0:
        logging.getLogger(__name__).warning(
            "the robot is not in view (camera offset %s): the image is only background", options.camera_offset
        )
    save_image(out, image)
    print(f"wrote {out} (posture {', '.join(f'{a:g}' for a in taken)})")


def _refuse_existing(out: Path, force: bool) -> None:
    """Refuse an ``--out`` file that exists unless ``force`` (nothing a command wrote is overwritten silently)."""
    if out.exists() and not force:
        raise FileExistsError(f"{out} exists; choose another --out or add --force to replace it")


def _check_writable(folder: Path) -> None:
    """Refuse an ``--out`` whose folder cannot be written, before any work."""
    from mirror_imitation.fileio import writable

    if not writable(folder):
        raise PermissionError(f"cannot write into {folder} (read-only or not yours); choose another --out")


def _cmd_dataset(args: argparse.Namespace) -> None:
    from mirror_imitation.posture.babbling import build_dataset

    options: DatasetOptions = build_from(args, DatasetOptions, "dataset")
    n_test = options.n_test if options.n_test is not None else options.n // 6
    config = BabblingConfig(n=options.n, n_test=n_test, seed=options.seed)
    out = Path(options.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name a .npz file")
    _refuse_existing(out, options.force)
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
    from mirror_imitation.posture.babbling import BabblingDataset
    from mirror_imitation.posture.vae import VAEConfig, train_vae

    files: TrainVaeFiles = build_from(args, TrainVaeFiles, "train-vae")
    build_from(args, VAEConfig, "vae")  # a bad value is refused before any file is touched
    out = Path(files.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} is a file, not a folder; choose another --out")
    if out.exists() and any(out.iterdir()) and not files.force:
        raise FileExistsError(f"{out} exists and is not empty; choose another --out or add --force")
    _check_writable(out)
    data = BabblingDataset.load(files.postures) if files.postures else None
    config = build_from(args, VAEConfig, "vae", dataset=data.config if data else BabblingConfig())
    m = train_vae(out, config, data=data, log=print)
    print(
        f"test NMAE {m['test_nmae_percent']:.2f}% (8 moving DoF: {m['test_nmae_moving_percent']:.2f}%), "
        f"latent round trip {m['latent_roundtrip']:.4f}, trained in {m['train_seconds']:.1f} s -> {out}"
    )


def _cmd_encode(args: argparse.Namespace) -> None:
    from mirror_imitation.perception import load_images, make_encoder

    options: EncodeOptions = build_from(args, EncodeOptions, "encode")
    encoder = make_encoder(options.encoder, pooling=options.pooling)
    images = load_images(list(options.images), size=224)
    encoder.encode(images[:1])  # warm-up: the first run of a model is slower
    t0 = time.perf_counter()
    features = encoder.encode(images)
    ms = (time.perf_counter() - t0) * 1000 / len(images)
    print(
        f"encoder {encoder.name}: {features.shape[1]} features per image, {ms:.1f} ms per image over {len(images)} image(s)"
    )


def _cmd_bench(args: argparse.Namespace) -> None:
    from mirror_imitation.apps.bench.config import BenchConfig
    from mirror_imitation.apps.bench.runner import run_bench, table, write_bench

    files: BenchFile = build_from(args, BenchFile, "bench")
    out = fileio.check_out_file(files.out, "--out")  # before the bench, not after
    _refuse_existing(out, files.force)
    config = build_from(args, BenchConfig, "bench")
    result = run_bench(config, log=None if args.quiet else lambda msg: print(msg, file=sys.stderr))
    write_bench(result, out)
    print(table(result))
    print(f"wrote {out}")


def _cmd_export(args: argparse.Namespace) -> None:
    """Export a run folder and print what was written."""
    from mirror_imitation.apps.export import export_lerobot

    options: ExportOptions = build_from(args, ExportOptions, "export")
    report = export_lerobot(options.run_dir, options.lerobot, fps=options.fps)
    if not args.quiet:
        for line in report.checked:
            print(f"checked: {line}", file=sys.stderr)
    print(report.line())


@dataclass(frozen=True)
class ExportOptions:
    """What ``export`` reads and where it writes the LeRobot datasets."""

    run_dir: str = field(
        default="",
        metadata=knob("run_dir", help="a finished run folder (mirror-imitation run --out RUN_DIR)", metavar="RUN_DIR"),
    )
    lerobot: str = field(
        default="",
        metadata=knob(
            "--lerobot",
            help="a new folder: OUT/mirror (phase 1) and OUT/twin (phase 2), each a LeRobot v3.0 dataset",
            metavar="OUT",
            required=True,
        ),
    )
    fps: int = field(
        default=10,  # apps.export.DEFAULT_FPS (not imported here: the parser stays light)
        metadata=knob("--fps", help="frames per second of the datasets", option_default=True),
    )


def add_commands(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add the tool commands to the subcommands ``sub``."""
    from mirror_imitation.apps.bench.config import BenchConfig
    from mirror_imitation.posture.vae import VAEConfig

    p = sub.add_parser("render", parents=parents, help="render the iCub in a posture to an image file")
    add_options(p, RenderOptions, "render")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("dataset", parents=parents, help="build the babbling posture dataset")
    add_options(p, DatasetOptions, "dataset")
    p.set_defaults(func=_cmd_dataset)

    p = sub.add_parser(
        "train-vae", parents=parents, help="train the posture VAE and export its encoder and decoder to ONNX"
    )
    add_options(p, TrainVaeFiles, "train-vae")
    add_options(p, VAEConfig, "vae")
    p.set_defaults(func=_cmd_train_vae)

    p = sub.add_parser(
        "encode", parents=parents, help="encode images with an image encoder; print the dimension and speed"
    )
    add_options(p, EncodeOptions, "encode")
    p.set_defaults(func=_cmd_encode)

    p = sub.add_parser(
        "bench",
        parents=parents,
        help="time every stage (render, encode, phase 1, phase 2, a whole run) against the compute limit, to JSON",
    )
    add_options(p, BenchFile, "bench")
    add_options(p, BenchConfig, "bench")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser(
        "export",
        parents=parents,
        help="write a finished run as LeRobot v3.0 datasets (frames rendered again; needs the export extra)",
    )
    add_options(p, ExportOptions, "export")
    p.set_defaults(func=_cmd_export)
