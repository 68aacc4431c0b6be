"""``mirror-imitation live``: the real-time mode; ``run``'s options plus the live session's own.

Every option is a knob: of the config, of ``run`` (:class:`~mirror_imitation.cli.run.RunOptions`),
of :class:`~mirror_imitation.apps.live.settings.LiveConfig`, of
:class:`~mirror_imitation.apps.live.settings.ServeOptions` and of :class:`LiveOptions`.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mirror_imitation.children import Terminated
from mirror_imitation.cli.options import add_options, build_from
from mirror_imitation.cli.run import add_run_arguments, config_from_args
from mirror_imitation.knobs import knob


@dataclass(frozen=True)
class LiveOptions:
    """What ``live`` watches and whether it serves a dashboard (the rest is in its other settings)."""

    source: tuple[str, ...] = field(
        default=("twin",),
        metadata=knob(
            "--source",
            help="what the imitator watches in phase 2: twin, webcam[:N] or video FILE (needs the live extra)",
            nargs="+",
            metavar="SOURCE",
            option_default=True,
        ),
    )
    serve: bool = field(
        default=False, metadata=knob("--serve", help="show the run on a dashboard in the browser", option_default=True)
    )


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mirror-imitation live`` besides those of ``run``."""
    from mirror_imitation.apps.live.settings import LiveConfig, ServeOptions

    add_options(p, LiveConfig, "live")
    add_options(p, LiveOptions, "live")
    add_options(p, ServeOptions, "serve")


def cmd_live(args: argparse.Namespace) -> None:
    """Run the live mode; exit 130 if interrupted, 1 if an agent failed."""
    from mirror_imitation.apps.live.app import run_live, summary_line
    from mirror_imitation.apps.live.settings import LiveConfig, ServeOptions
    from mirror_imitation.apps.live.sources import parse_source
    from mirror_imitation.apps.run.folder import new_run_dir

    if args.resume is not None:
        raise ValueError("live runs cannot be resumed; start phase 2 from a saved memory with --memory DIR/memory.npz")
    options: LiveOptions = build_from(args, LiveOptions, "live")
    source = parse_source(list(options.source))
    config = config_from_args(args)
    live = build_from(args, LiveConfig, "live")
    out = Path(args.out) if args.out is not None else new_run_dir("runs", f"live-{config.preset}")
    serve = build_from(args, ServeOptions, "serve") if options.serve else None
    print(f"results: {out}", file=sys.stderr)
    report = run_live(config, live, out, serve=serve, source=source, rerun=args.rerun)
    print(summary_line(report))
    if report.outcome.status == "interrupted":
        print(f"interrupted: what the run had is in {out}", file=sys.stderr)
        raise SystemExit(143 if isinstance(report.interrupt, Terminated) else 130)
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
    add_run_arguments(p, skip=("no_cache",))
    add_live_arguments(p)
    p.set_defaults(func=cmd_live)
