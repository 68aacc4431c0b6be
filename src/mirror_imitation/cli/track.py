"""``mirror-imitation track``: sweep each moving joint alone and measure how the imitator follows it.

Its options are ``run``'s (a preset, every config knob, ``--out``, ``--config``,
``--no-progress``, ``--no-cache``) and :class:`TrackOptions`'.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mirror_imitation.apps.live.settings import MAX_HOLD_S, MAX_JOINT_SPEED, MIN_JOINT_SPEED
from mirror_imitation.cli.options import add_options, build_from
from mirror_imitation.cli.run import add_run_arguments, config_from_args
from mirror_imitation.experiment.tracking import MAX_STEPS, MIN_STEPS
from mirror_imitation.knobs import check_knobs, knob


@dataclass(frozen=True)
class TrackOptions:
    """How the joints are swept and how the live twin shows the sweep."""

    steps: int = field(
        default=9,
        metadata=knob(
            "--steps",
            help="values each moving joint is swept over, from the bottom to the top of its range",
            minimum=MIN_STEPS,
            maximum=MAX_STEPS,
            option_default=True,
        ),
    )
    hold_s: float = field(
        default=2.0,
        metadata=knob(
            "--hold", help="live: seconds the twin holds each swept posture", positive=True, maximum=MAX_HOLD_S
        ),
    )
    joint_speed: float = field(
        default=45.0,
        metadata=knob(
            "--joint-speed",
            help="live: deg/s of the fastest joint of a movement",
            minimum=MIN_JOINT_SPEED,
            maximum=MAX_JOINT_SPEED,
        ),
    )
    no_live: bool = field(
        default=False,
        metadata=knob("--no-live", help="the batch path only (no live session)", option_default=True),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "track")


def cmd_track(args: argparse.Namespace) -> None:
    """Measure the tracking of every moving joint in the batch path and live; print the table."""
    from mirror_imitation.apps.run.folder import check_new_out, new_run_dir
    from mirror_imitation.apps.track import TRACKING_FILE, check_config, run_tracking

    options: TrackOptions = build_from(args, TrackOptions, "track")
    if args.out is not None and not args.out.strip():
        raise ValueError("--out is empty; give a folder name (or leave --out out for a new folder under runs/)")
    config = config_from_args(args)
    check_config(config)
    out = Path(args.out) if args.out is not None else new_run_dir("runs", f"track-{config.preset}")
    check_new_out(out, "track")
    print(f"results: {out}", file=sys.stderr)
    report = run_tracking(
        config,
        out,
        steps=options.steps,
        hold_s=options.hold_s,
        joint_speed=options.joint_speed,
        live=not options.no_live,
        cache=not args.no_cache,
        progress=not args.no_progress,
    )
    print(report.table)
    print(f"tracking of {len(report.result['paths']['batch']['joints'])} joints in {out / TRACKING_FILE}")


def add_command(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add ``track`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "track", parents=parents, help="sweep each moving joint alone: slope and r of the imitator's, batch and live"
    )
    add_run_arguments(p, skip=("resume", "render_workers", "rerun"))
    add_options(p, TrackOptions, "track")
    p.set_defaults(func=cmd_track)
