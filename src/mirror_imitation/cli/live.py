"""``mirror-imitation live``: the real-time mode; ``run``'s options plus the live session's own."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirror_imitation.cli.run import add_run_arguments, config_from_args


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
        "--perception-batch",
        default=None,
        metavar="N",
        help="phase 1: encode the newest mirror frame and up to N-1 unseen ones in one call instead of dropping them "
        "(default 1: the newest only)",
    )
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
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address of the dashboard (default: %(default)s, this machine; then only localhost Host names are answered)",
    )
    p.add_argument("--port", type=int, default=8765, help="port of the dashboard (default: %(default)s)")
    p.add_argument(
        "--exit-when-done", action="store_true", help="with --serve, stop the dashboard when the run is over"
    )


def cmd_live(args: argparse.Namespace) -> None:
    """Run the live mode; exit 130 if interrupted, 1 if an agent failed."""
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
        "perception_batch": args.perception_batch,
    }
    live = LiveConfig(**{k: v for k, v in knobs.items() if v is not None})
    out = Path(args.out) if args.out is not None else new_run_dir("runs", f"live-{config.preset}")
    serve = ServeOptions(host=args.host, port=args.port, stay=not args.exit_when_done) if args.serve else None
    print(f"results: {out}", file=sys.stderr)
    report = run_live(config, live, out, serve=serve, source=source, rerun=args.rerun)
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


def add_command(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add ``live`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "live", parents=parents, help="the real-time mode: agents on a blackboard, optionally a browser dashboard"
    )
    add_run_arguments(p)
    add_live_arguments(p)
    p.set_defaults(func=cmd_live)
