"""``mirror-imitation study``: a grid of runs x seeds, recorded once and replayed (its knobs are flat config names)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirror_imitation.apps.study.backends import BACKENDS
from mirror_imitation.experiment.config import FIELDS


def cmd_study(args: argparse.Namespace) -> None:
    """Run (or finish) a parameter study and print its timing and final line."""
    from mirror_imitation.apps.run.folder import resume_command
    from mirror_imitation.apps.study.backends import make_backend
    from mirror_imitation.apps.study.runner import STUDY_FILE, final_line, load_saved, new_study_dir, run_study
    from mirror_imitation.apps.study.spec import StudySpec, inline_spec

    inline = args.grid or args.set or args.condition or args.preset or args.seeds is not None
    if args.resume is not None:
        if args.spec or inline or args.out:
            raise ValueError(
                "--resume DIR continues the study saved in DIR; give no SPEC, --grid, --set, --preset or --out"
            )
        out = Path(args.resume)
        spec, _ = load_saved(out)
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
        print(f"study {spec.name}: {spec.n_cells} cells on {backend.name}; results: {out}", file=sys.stderr)
        outcome = run_study(spec, out, backend, progress=not args.no_progress, resume=args.resume is not None)
    except KeyboardInterrupt:
        if (out / STUDY_FILE).is_file():
            print(f"\ninterrupted; the finished cells are kept: {resume_command('study', out)}", file=sys.stderr)
        else:
            print("\ninterrupted before the study folder was made", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        backend.close()
    print(
        f"{outcome.seconds_wall:.1f} s in all; workers spent {outcome.seconds_recording:.1f} s recording "
        f"and {outcome.seconds_cells:.1f} s replaying cells"
    )
    print(final_line(outcome))


def add_command(sub: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]) -> None:
    """Add ``study`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "study", parents=parents, help="a parameter study: a grid of runs x seeds, recorded once, replayed"
    )
    p.add_argument("spec", nargs="?", default=None, help="a TOML study file (see studies/)")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        help="knob=v1,v2,... (repeat for more knobs); knobs: " + ", ".join(FIELDS) + " (or section.field)",
    )
    p.add_argument("--seeds", default=None, help="phase-1 seeds: A-B or a,b,c (default 0)")
    p.add_argument("--preset", action="append", default=[], help="a preset (repeat for several; default paper)")
    p.add_argument("--set", action="append", default=[], help="knob=value for every cell")
    p.add_argument("--condition", action="append", default=[], help="NAME:knob=value;knob=value (repeat)")
    p.add_argument("--name", default="study", help="the study's name (inline studies)")
    p.add_argument("--out", default=None, help="results folder (default: a new one under studies/results/)")
    p.add_argument("--resume", default=None, help="finish an interrupted study in this folder")
    p.add_argument("--backend", default="local", choices=BACKENDS, help="where tasks run (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, help="worker processes or Ray CPUs (default: every core)")
    p.add_argument("--address", default=None, help="a Ray cluster's head host:port (with --backend ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_study)
