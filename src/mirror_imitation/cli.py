"""The ``mirror-imitation`` command: parse options, build a config, call an application.

Subcommands: ``render``, ``dataset``, ``train-vae``, ``encode``, ``run``, ``study``, ``live``, ``bench``.
``mirror-imitation <command> --help`` lists each one's options. Errors the
user can fix are printed as one ``error:`` line (exit 2); Ctrl-C during a run
says how to resume it (exit 130).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from mirror_imitation import __version__
from mirror_imitation.experiment.config import (
    CALIBRATIONS,
    FIELDS,
    GOAL_KINDS,
    PATHS,
    PRESETS,
    SPLITS,
    TWIN_SHOWS,
    ExperimentConfig,
    parse_d,
)
from mirror_imitation.posture.codec import CODECS

VALUE_OPTIONS = ("--posture", "--camera-offset")
"""Options whose value may start with '-' (a negative first number): joined to it as --opt=VALUE."""

_NEGATIVE_NUMBER = re.compile(r"^-[0-9.]")


def _floats3(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,z in metres (e.g. 0,0.1,0), got {text!r}")
    return values  # type: ignore[return-value]


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--posture -40,60,...`` as ``--posture=-40,60,...`` so argparse does not take the value for an option."""
    out: list[str] = []
    items = list(argv)
    i = 0
    while i < len(items):
        arg = items[i]
        if arg in VALUE_OPTIONS and i + 1 < len(items) and _NEGATIVE_NUMBER.match(items[i + 1]):
            out.append(f"{arg}={items[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _cmd_render(args: argparse.Namespace) -> None:
    from mirror_imitation.core.joints import parse_posture
    from mirror_imitation.figures import IMAGE_FORMATS, save_image
    from mirror_imitation.sim import make_body
    from mirror_imitation.sim.scene import Appearance, Camera, parse_color
    from mirror_imitation.sim.scenes import look, parse_scene

    scene = parse_scene(args.scene)
    look(scene, color=args.color, background=args.background)[1].check_files()
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name an image file such as {out / 'robot.png'}")
    if out.suffix.lower() not in IMAGE_FORMATS:
        raise ValueError(f"--out {out}: name the image file with one of {', '.join(sorted(IMAGE_FORMATS))}")
    posture = parse_posture(args.posture)
    base = Appearance(background=parse_color("white"))
    appearance, scene = look(scene, base, color=args.color, background=args.background)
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


def _cmd_dataset(args: argparse.Namespace) -> None:
    from mirror_imitation.posture.babbling import BabblingConfig, build_dataset

    config = BabblingConfig(n=args.n, n_test=args.n_test if args.n_test is not None else args.n // 6, seed=args.seed)
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name a .npz file")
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
    from mirror_imitation.posture.babbling import BabblingConfig, BabblingDataset
    from mirror_imitation.posture.vae import VAEConfig, train_vae

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} is a file, not a folder; choose another --out")
    if out.exists() and any(out.iterdir()) and not args.force:
        raise FileExistsError(f"{out} exists and is not empty; choose another --out or add --force")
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

    lists = {k: getattr(args, k) for k in ("bodies", "encoders", "batch_sizes", "workers", "rules")}
    names = ("frames", "twin_postures", "repeats", "images", "t", "run_workers")
    numbers = {k: getattr(args, k) for k in names if getattr(args, k) is not None}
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
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; name a .json file")
    result = run_bench(config, log=None if args.quiet else lambda msg: print(msg, file=sys.stderr))
    write_bench(result, out)
    print(table(result))
    print(f"wrote {out}")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mirror-imitation run``; each dest is a flat config field (see ``FIELDS``)."""
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="base setting (default: paper)")
    p.add_argument("--out", default=None, help="results folder (default: a new one under runs/); never overwritten")
    p.add_argument("--seed", type=int, default=None, help="babbling seed of phase 1 (default 0)")
    p.add_argument("--t", type=int, default=None, help="number of pairs to collect")
    p.add_argument("--d", default=None, help="scale of the association: sqrt, 1/n or a number")
    p.add_argument("--eps", type=float, default=None, help="phase-1 accuracy in latent units")
    p.add_argument("--encoder", default=None, help="image encoder: dinov2-vits14, pixels[:S], random-vit, onnx:PATH")
    p.add_argument("--pooling", default=None, help="ViT pooling: cls, mean, grid:G, cls+mean")
    p.add_argument("--rule", default=None, help="association rule: dot (paper), cosine, rbf, zcosine")
    p.add_argument("--body", default=None, help="body backend (default pybullet-icub)")
    p.add_argument("--postures", default=None, dest="postures_file", help="JSON list of 10-angle postures for the twin")
    p.add_argument("--test-seed", type=int, default=None, help="seed that draws the held-out postures (default 0)")
    p.add_argument("--n-test", type=int, default=None, help="number of held-out postures (default 100)")
    p.add_argument(
        "--split", default=None, choices=SPLITS, help="draw held-out postures from test (default) or validation"
    )
    p.add_argument("--color", default=None, help="the twin's cover colour: red, blue, ..., '#rrggbb'")
    p.add_argument("--background", default=None, help="the twin's background colour (wins over --twin-scene's)")
    p.add_argument(
        "--scene", default=None, help="phase 1's scene: clean (default), room, outdoor, ... [:key=value,...]"
    )
    p.add_argument(
        "--twin-scene",
        default=None,
        dest="twin_scene",
        help="the twin's scene, e.g. room:background=brick,light=0.6,noise=0.02 (default clean)",
    )
    p.add_argument("--camera-offset", type=_floats3, default=None, help="shift of the view of the twin, x,y,z metres")
    p.add_argument(
        "--present-test", action="store_true", default=None, help="present the showcase postures in phase 1 first"
    )
    p.add_argument("--step-deg", type=float, default=None, help="joint step per frame while babbling (default 3)")
    p.add_argument(
        "--path",
        default=None,
        choices=PATHS,
        help="babbling moves in a straight line in joint space (default) or latent space",
    )
    p.add_argument(
        "--latent-range",
        type=float,
        default=None,
        help="babbling goals G(z) with z uniform in [-r, r]^2 (default 1, the paper's)",
    )
    p.add_argument(
        "--goals",
        default=None,
        choices=GOAL_KINDS,
        help="babbling goes to G(z), z in the latent box (default, the paper's), to postures of the dataset's train "
        "split, or (cover) to the one of --cover-candidates such postures farthest from the goals visited so far",
    )
    p.add_argument(
        "--cover-candidates", type=int, default=None, help="with --goals cover: candidates per goal (default 16)"
    )
    p.add_argument(
        "--flip",
        action="store_true",
        default=None,
        help="phase 1 also offers each frame flipped left-right with the arms swapped (the body is symmetric)",
    )
    p.add_argument("--max-frames", type=int, default=None, help="safety cap on phase-1 frames (default 5000)")
    p.add_argument(
        "--no-mirror", action="store_false", default=None, dest="mirror", help="phase 1 sees an unflipped front view"
    )
    p.add_argument("--vae", default=None, dest="vae_dir", help="VAE folder (default: the packaged VAE)")
    p.add_argument(
        "--posture-model",
        default=None,
        choices=CODECS,
        help="vae (default) or identity: the joint angles themselves, the control that shows what the VAE costs",
    )
    p.add_argument(
        "--latent-dim",
        type=int,
        default=None,
        help="k, the VAE's latent dimension, 1-10 (default 2, the packaged VAE; others are trained once and cached)",
    )
    p.add_argument(
        "--vae-per-arm", action="store_true", default=None, help="a VAE with one latent block per arm (k even)"
    )
    p.add_argument(
        "--per-arm",
        action="store_true",
        default=None,
        help="associate each arm on its own: keys of each image half, one value block per arm",
    )
    p.add_argument(
        "--d-phase1", default=None, help="scale of phase 1's novelty test (default: d; the authors' code used 50)"
    )
    p.add_argument(
        "--calibrate",
        default=None,
        choices=CALIBRATIONS,
        help="the robot picks d for phase 2 itself: by its own unkept mirror frames, or leave-one-out (default none)",
    )
    p.add_argument(
        "--twin-shows",
        default=None,
        choices=TWIN_SHOWS,
        help="the twin takes a held-out posture x projected onto the posture model (G(H(x)), the paper's) or raw x",
    )
    p.add_argument("--config", default=None, dest="config_file", help="repeat the run of a saved config.json")
    p.add_argument(
        "--resume",
        default=None,
        help="finish an interrupted run in this folder from its config.json (no other options)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--render-workers",
        type=int,
        default=0,
        help="processes that render (phase 1 and the twin) while the main one encodes (same results; default 0)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="neither read nor write the key cache (phase-1 frames and twin keys of earlier runs and studies)",
    )


def config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    """The resolved config of ``run`` options: a saved config (``--config``) or a preset, then the options."""
    overrides = {name: getattr(args, name) for name in FIELDS if getattr(args, name, None) is not None}
    for name in ("d", "d_phase1"):
        if name in overrides:
            overrides[name] = parse_d(overrides[name])
    if args.config_file:
        from mirror_imitation.fileio import read_json

        if args.preset is not None:
            raise ValueError(
                "--config repeats a saved run with its own preset; drop --preset (other options still apply)"
            )
        return ExperimentConfig.from_dict(read_json(args.config_file)).override(overrides)
    return ExperimentConfig.from_preset(args.preset or "paper", **overrides)


def _given_run_options(args: argparse.Namespace) -> list[str]:
    """The ``run`` options given on the command line (besides --resume and the output switches)."""
    given = [name for name in FIELDS if getattr(args, name, None) is not None]
    given += [name for name in ("preset", "out", "config_file") if getattr(args, name, None) is not None]
    return [
        "--"
        + {"postures_file": "postures", "vae_dir": "vae", "config_file": "config", "mirror": "no-mirror"}.get(
            n, n
        ).replace("_", "-")
        for n in given
    ]


def _cmd_run(args: argparse.Namespace) -> None:
    from mirror_imitation.apps.run import detail_line, resume_config, run_experiment, summary_line
    from mirror_imitation.apps.runfolder import new_run_dir

    if args.resume is not None:
        others = _given_run_options(args)
        if others:
            raise ValueError(
                f"--resume finishes a run with the settings in its config.json; it takes no other run options (got {', '.join(others)}). "
                "To change settings, start a new run: mirror-imitation run --config DIR/config.json --out NEW [options]"
            )
        out = Path(args.resume)
        config = resume_config(out)
    else:
        if args.out is not None and not args.out.strip():
            raise ValueError("--out is empty; give a folder name (or leave --out out for a new folder under runs/)")
        config = config_from_args(args)
        out = Path(args.out) if args.out is not None else new_run_dir("runs", config.preset)
    print(f"results: {out}", file=sys.stderr)
    if args.render_workers < 0:
        raise ValueError(f"--render-workers must be 0 or more, got {args.render_workers}")
    if args.resume is not None and args.no_cache:
        print(
            "note: --no-cache leaves out the key cache only; --resume still reuses the phase 1 saved in "
            f"{out} if it is whole (to redo phase 1 without the cache, start a new run: "
            f"--config {out / 'config.json'} --out NEW --no-cache)",
            file=sys.stderr,
        )
    result = run_experiment(
        config,
        out,
        progress=not args.no_progress,
        resume=args.resume is not None,
        render_workers=args.render_workers,
        cache=not args.no_cache,
    )
    print(detail_line(result, out))
    print(summary_line(result, config))


def _cmd_study(args: argparse.Namespace) -> None:
    from mirror_imitation.apps.study.backends import make_backend
    from mirror_imitation.apps.study.runner import STUDY_FILE, final_line, new_study_dir, run_study
    from mirror_imitation.apps.study.spec import StudySpec, inline_spec

    inline = args.grid or args.set or args.condition or args.preset or args.seeds is not None
    if args.resume is not None:
        if args.spec or inline or args.out:
            raise ValueError(
                "--resume DIR continues the study saved in DIR; give no SPEC, --grid, --set, --preset or --out"
            )
        from mirror_imitation.fileio import read_json

        out = Path(args.resume)
        if not (out / STUDY_FILE).is_file():
            raise FileNotFoundError(f"{out} holds no {STUDY_FILE}: not a study folder to resume")
        spec = StudySpec.from_mapping(read_json(out / STUDY_FILE)["spec"])
    else:
        if args.spec and inline:
            raise ValueError(
                "give a SPEC file or inline options (--grid, --seeds, --preset, --set, --condition), not both"
            )
        if not args.spec and not args.grid:
            raise ValueError("give a SPEC file (see studies/) or at least one --grid knob=v1,v2")
        spec = (
            StudySpec.from_file(args.spec)
            if args.spec
            else inline_spec(args.grid, args.seeds or "0", args.preset, args.set, args.condition, args.name)
        )
        if args.out is not None and not args.out.strip():
            raise ValueError("--out is empty; give a folder name")
        out = Path(args.out) if args.out else new_study_dir(spec.name)
    backend = make_backend(args.backend, workers=args.workers, address=args.address)
    try:
        print(f"study {spec.name}: {len(spec.cells())} cells on {backend.name}; results: {out}", file=sys.stderr)
        outcome = run_study(spec, out, backend, progress=not args.no_progress, resume=args.resume is not None)
    finally:
        backend.close()
    print(
        f"{outcome.seconds_wall:.1f} s in all; workers spent {outcome.seconds_recording:.1f} s recording "
        f"and {outcome.seconds_cells:.1f} s replaying cells"
    )
    print(final_line(outcome))


def _cmd_live(args: argparse.Namespace) -> None:
    from mirror_imitation.apps.live.app import ServeOptions, run_live, summary_line
    from mirror_imitation.apps.live.session import LiveConfig
    from mirror_imitation.apps.live.sources import parse_source
    from mirror_imitation.apps.runfolder import new_run_dir

    if args.resume is not None:
        raise ValueError("live runs cannot be resumed; start phase 2 from a saved memory with --memory DIR/memory.npz")
    source = parse_source(args.source)
    config = config_from_args(args)
    knobs = {
        "joint_speed": args.joint_speed,
        "clock": args.clock,
        "duration": args.duration,
        "hold_s": args.hold,
        "memory": args.memory,
        "showcase": args.showcase,
        "render_process": False if args.render_in_thread else None,
        "game": args.game or None,
        "still_threshold": args.still_threshold,
        "still_frames": args.still_frames,
    }
    live = LiveConfig(**{k: v for k, v in knobs.items() if v is not None})
    out = Path(args.out) if args.out is not None else new_run_dir("runs", f"live-{config.preset}")
    serve = ServeOptions(host=args.host, port=args.port, stay=not args.exit_when_done) if args.serve else None
    print(f"results: {out}", file=sys.stderr)
    report = run_live(config, live, out, serve=serve, source=source)
    print(summary_line(report))
    if report.outcome.status == "interrupted":
        print(f"interrupted: what the run had is in {out}", file=sys.stderr)
        raise SystemExit(130)
    if report.outcome.status == "failed":
        failures = "; ".join(f"{f['agent']}: {f['error']}" for f in report.outcome.failures)
        print(
            f"error: the live run stopped because an agent failed ({failures}); results so far in {out}",
            file=sys.stderr,
        )
        raise SystemExit(1)


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mirror-imitation live`` besides those of ``run``."""
    p.add_argument(
        "--joint-speed", type=float, default=None, help="deg/s of the fastest joint of a movement (default 45)"
    )
    p.add_argument("--clock", default=None, choices=("wall", "sim"), help="real time (default) or a simulated clock")
    p.add_argument("--duration", type=float, default=None, help="stop after this many clock seconds at the latest")
    p.add_argument("--hold", type=float, default=None, help="seconds the twin holds each test posture (default 2)")
    p.add_argument("--memory", default=None, help="skip phase 1: start phase 2 from this saved memory.npz")
    p.add_argument(
        "--no-showcase",
        action="store_false",
        default=None,
        dest="showcase",
        help="the twin shows only the held-out postures, not the 8 showcase ones first",
    )
    p.add_argument(
        "--render-in-thread",
        action="store_true",
        help="with the wall clock, render in the camera threads instead of child processes (slower: PyBullet holds the GIL)",
    )
    p.add_argument(
        "--source",
        nargs="+",
        default=["twin"],
        metavar="SOURCE",
        help="what the imitator watches in phase 2: twin (default), webcam[:N] or video FILE (needs the live extra)",
    )
    p.add_argument(
        "--game",
        action="store_true",
        help="phase 1 is the imitation game: the robot shows postures and the person of --source imitates them",
    )
    p.add_argument(
        "--still-threshold",
        type=float,
        default=None,
        help="game: the person holds still while the mean frame difference is below this (0-255, default 2)",
    )
    p.add_argument("--still-frames", type=int, default=None, help="game: frames the person must hold still (default 3)")
    p.add_argument("--serve", action="store_true", help="show the run on a dashboard in the browser")
    p.add_argument("--host", default="127.0.0.1", help="address of the dashboard (default 127.0.0.1: this machine)")
    p.add_argument("--port", type=int, default=8765, help="port of the dashboard (default 8765)")
    p.add_argument(
        "--exit-when-done", action="store_true", help="with --serve, stop the dashboard when the run is over"
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``mirror-imitation`` command."""
    parser = argparse.ArgumentParser(prog="mirror-imitation", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirror-imitation {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", help="say more (debug messages)")
    common.add_argument("-q", "--quiet", action="store_true", help="only errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", parents=[common], help="render the iCub in a posture to an image file")
    p.add_argument("--posture", required=True, help="10 angles in degrees, right arm then left arm: a1,...,a10")
    p.add_argument("--color", default=None, help="cover colour: red (default), blue, green, ..., '#rrggbb' or 'r,g,b'")
    p.add_argument(
        "--background", default=None, help="background: a colour (white), a photo (brick, grass, ...) or an image file"
    )
    p.add_argument("--scene", default="clean", help="scene: clean (default), room, outdoor, ... [:key=value,...]")
    p.add_argument("--camera-offset", type=_floats3, default=(0.0, 0.0, 0.0), help="camera shift x,y,z in metres")
    p.add_argument("--mirror", action="store_true", help="the left-right flipped view of a real mirror")
    p.add_argument("--body", default="pybullet-icub", help="body backend")
    p.add_argument("--out", required=True, help="output image file (.png, .jpg, ...)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("dataset", parents=[common], help="build the babbling posture dataset")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--n", type=int, default=60_000, help="number of postures (a multiple of 4)")
    p.add_argument("--n-test", type=int, default=None, help="test split size (default n/6: 10,000 of 60,000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.set_defaults(func=_cmd_dataset)

    p = sub.add_parser(
        "train-vae", parents=[common], help="train the posture VAE and export its encoder and decoder to ONNX"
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
        "encode", parents=[common], help="encode images with an image encoder; print the dimension and speed"
    )
    p.add_argument("images", nargs="+", help="image files (PNG, JPEG, ...)")
    p.add_argument(
        "--encoder", default="dinov2-vits14", help="encoder name (dinov2-vits14, pixels, random-vit, onnx:PATH)"
    )
    p.add_argument("--pooling", default="cls", help="token pooling of ViT encoders (cls, mean, grid:G, cls+mean)")
    p.set_defaults(func=_cmd_encode)

    p = sub.add_parser(
        "bench",
        parents=[common],
        help="time every stage (render, encode, phase 1, phase 2, a whole run) against the compute limit, to JSON",
    )
    p.add_argument("--out", default="bench.json", help="output JSON file (default bench.json)")
    p.add_argument("--bodies", default=None, help="body backends, comma-separated (default: every installed one)")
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

    p = sub.add_parser("run", parents=[common], help="run the whole experiment: mirror phase, twin phase, NMAE")
    add_run_arguments(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "study", parents=[common], help="a parameter study: a grid of runs x seeds, recorded once, replayed"
    )
    p.add_argument("spec", nargs="?", default=None, help="a TOML study file (see studies/)")
    p.add_argument("--grid", action="append", default=[], help="knob=v1,v2,... (repeat for more knobs)")
    p.add_argument("--seeds", default=None, help="phase-1 seeds: A-B or a,b,c (default 0)")
    p.add_argument("--preset", action="append", default=[], help="a preset (repeat for several; default paper)")
    p.add_argument("--set", action="append", default=[], help="knob=value for every cell")
    p.add_argument("--condition", action="append", default=[], help="NAME:knob=value;knob=value (repeat)")
    p.add_argument("--name", default="study", help="the study's name (inline studies)")
    p.add_argument("--out", default=None, help="results folder (default: a new one under studies/results/)")
    p.add_argument("--resume", default=None, help="finish an interrupted study in this folder")
    p.add_argument("--backend", default="local", choices=("local", "ray"), help="where tasks run (default local)")
    p.add_argument("--workers", type=int, default=None, help="worker processes or Ray CPUs (default: every core)")
    p.add_argument("--address", default=None, help="a Ray cluster's head host:port (with --backend ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser(
        "live", parents=[common], help="the real-time mode: agents on a blackboard, optionally a browser dashboard"
    )
    add_run_arguments(p)
    add_live_arguments(p)
    p.set_defaults(func=_cmd_live)
    return parser


def setup_logging(verbose: bool, quiet: bool) -> None:
    """Messages of the package's loggers to stderr: warnings by default, debug with -v, errors with -q."""
    level = logging.DEBUG if verbose else logging.ERROR if quiet else logging.INFO
    logger = logging.getLogger("mirror_imitation")
    for handler in list(logger.handlers):
        if getattr(handler, "_mirror_imitation", False):
            logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    handler._mirror_imitation = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    logger.setLevel(level)


def _os_error_message(err: OSError) -> str:
    where = f" {err.filename}" if err.filename else ""
    hints = {
        28: "free some disk space",
        30: "the file system is read-only: choose another --out or MIRROR_IMITATION_CACHE",
    }
    hint = hints.get(err.errno or 0, "check the path and its permissions (or set MIRROR_IMITATION_CACHE for the cache)")
    return f"cannot use{where}: {err.strerror or err}; {hint}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mirror-imitation`` console script."""
    from mirror_imitation.apps.run import RunInterrupted
    from mirror_imitation.experiment.overlap import RenderWorkerError

    args = build_parser().parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    setup_logging(args.verbose, args.quiet)
    func: Callable[[argparse.Namespace], None] = args.func
    try:
        func(args)
    except RunInterrupted as err:
        print(f"\n{err}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    except RenderWorkerError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except (ValueError, OSError, ModuleNotFoundError, MemoryError) as err:
        raised_by_os = isinstance(err, OSError) and err.errno is not None
        print(f"error: {_os_error_message(err) if raised_by_os else err}", file=sys.stderr)  # type: ignore[arg-type]
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
