"""``mirror-imitation run``: one experiment; its options are generated from the config's knobs and :class:`RunOptions`."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mirror_imitation.cli.options import (
    add_config_options,
    add_options,
    config_overrides,
    given_config_flags,
    name_the_option,
)
from mirror_imitation.experiment.config import PRESETS, ExperimentConfig
from mirror_imitation.experiment.workercount import check_workers
from mirror_imitation.knobs import knob


@dataclass(frozen=True)
class RunOptions:
    """The options of ``run`` (``live`` has them too, but ``no_cache``) that are not config fields."""

    preset: str | None = field(
        default=None,
        metadata=knob(
            "--preset",
            help="base setting (best and paper have no focus: they need a clean scene; before a photo add --focus align:pool=100)",
            choices=sorted(PRESETS),
            unset="paper",
        ),
    )
    out: str | None = field(
        default=None,
        metadata=knob("--out", help="results folder; never overwritten", unset="a new one under runs/"),
    )
    config_file: str | None = field(
        default=None, metadata=knob("--config", help="repeat the run of a saved config.json", metavar="CONFIG_FILE")
    )
    resume: str | None = field(
        default=None,
        metadata=knob(
            "--resume",
            help="finish an interrupted run in this folder from its config.json (no other options)",
            metavar="RESUME",
        ),
    )
    no_progress: bool = field(
        default=False, metadata=knob("--no-progress", help="no progress bars", option_default=True)
    )
    render_workers: int = field(
        default=0,
        metadata=knob(
            "--render-workers",
            help="processes that render (phase 1 and the twin) while the main one encodes (same results)",
            option_default=True,
        ),
    )
    rerun: str | None = field(
        default=None,
        metadata=knob(
            "--rerun",
            metavar="FILE.rrd",
            help="also write a Rerun recording (frames, joints, pairs, answers, errors); needs the viz extra",
        ),
    )
    no_cache: bool = field(
        default=False,
        metadata=knob(
            "--no-cache",
            help="neither read nor write the key cache (phase-1 frames and twin keys of earlier runs and studies)",
            option_default=True,
        ),
    )


def add_run_arguments(p: argparse.ArgumentParser, *, skip: tuple[str, ...] = ()) -> None:
    """The options of ``mirror-imitation run`` (``live`` has them too): a preset, every config knob, the run's own."""
    add_options(
        p, RunOptions, "run", skip=("config_file", "resume", "no_progress", "render_workers", "rerun", "no_cache")
    )
    add_config_options(p)
    add_options(p, RunOptions, "run", skip=("preset", "out", *skip))


def config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    """The resolved config of ``run`` options: a saved config (``--config``) or a preset, then the options.

    A value out of range that an option gave is reported with the option (:func:`name_the_option`).
    """
    try:
        return _config_from_args(args)
    except ValueError as err:
        raise name_the_option(err, args) from err


def _config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    overrides = config_overrides(args)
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
    given = given_config_flags(args)
    named = {"preset": "--preset", "out": "--out", "config_file": "--config"}
    return given + [flag for dest, flag in named.items() if getattr(args, dest, None) is not None]


def cmd_run(args: argparse.Namespace) -> None:
    """Run one experiment (or finish an interrupted one) and print its result lines."""
    from mirror_imitation.apps.run.batch import detail_line, resume_config, run_experiment, summary_line
    from mirror_imitation.apps.run.folder import new_run_dir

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
    check_workers(args.render_workers, "--render-workers")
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
        rerun=args.rerun,
        cache=not args.no_cache,
    )
    print(detail_line(result, out))
    print(summary_line(result, config))


def add_command(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add ``run`` to the subcommands ``sub``."""
    p = sub.add_parser("run", parents=parents, help="run the whole experiment: mirror phase, twin phase, NMAE")
    add_run_arguments(p)
    p.set_defaults(func=cmd_run)
