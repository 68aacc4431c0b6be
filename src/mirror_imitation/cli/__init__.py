"""The ``mirror-imitation`` command: parse options, build a config, call an application.

Subcommands: ``render``, ``dataset``, ``train-vae``, ``encode``, ``run``, ``study``, ``live``, ``track``, ``bench``, ``export``.
``mirror-imitation <command> --help`` lists each one's options. Errors the
user can fix are printed as one ``error:`` line (exit 2); Ctrl-C during a run
says how to resume it (exit 130). One module per command family:
:mod:`~mirror_imitation.cli.run`, :mod:`~mirror_imitation.cli.live`,
:mod:`~mirror_imitation.cli.study`, :mod:`~mirror_imitation.cli.tools`; the
options that set config fields are generated from the config's knobs
(:mod:`~mirror_imitation.cli.options`).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from mirror_imitation import __version__, fileio
from mirror_imitation.children import Terminated
from mirror_imitation.cli import live, run, study, tools, track
from mirror_imitation.cli.options import VALUE_OPTIONS, join_negative_values
from mirror_imitation.cli.run import add_run_arguments, config_from_args

__all__ = ["VALUE_OPTIONS", "add_run_arguments", "build_parser", "config_from_args", "join_negative_values", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``mirror-imitation`` command."""
    parser = argparse.ArgumentParser(prog="mirror-imitation", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirror-imitation {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", help="say more (debug messages)")
    common.add_argument("-q", "--quiet", action="store_true", help="only errors")
    sub = parser.add_subparsers(dest="command", required=True)
    tools.add_commands(sub, [common])
    run.add_command(sub, [common])
    study.add_command(sub, [common])
    live.add_command(sub, [common])
    track.add_command(sub, [common])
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
    other = "check the path and its permissions"
    if err.filename and fileio.in_cache(err.filename):
        other += f" (or set {fileio.CACHE_ENV} to another cache folder)"
    elif not err.filename:
        other += f" (or, for the cache, set {fileio.CACHE_ENV})"
    hints[30] = "the file system is read-only: choose another --out" + (
        f" or {fileio.CACHE_ENV}" if not err.filename or fileio.in_cache(err.filename) else ""
    )
    hint = hints.get(err.errno or 0, other)
    return f"cannot use{where}: {err.strerror or err}; {hint}"


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def _stopped_code(terminated: bool) -> int:
    return 128 + signal.SIGTERM if terminated else 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mirror-imitation`` console script."""
    from mirror_imitation.apps.run.batch import RunInterrupted
    from mirror_imitation.experiment.overlap import RenderWorkerError

    args = build_parser().parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    setup_logging(args.verbose, args.quiet)
    func: Callable[[argparse.Namespace], None] = args.func
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        func(args)
    except RunInterrupted as err:
        print(f"\n{err}", file=sys.stderr)
        return _stopped_code(isinstance(err.__context__, Terminated))
    except KeyboardInterrupt as err:
        print("\nterminated" if isinstance(err, Terminated) else "\ninterrupted", file=sys.stderr)
        return _stopped_code(isinstance(err, Terminated))
    except RenderWorkerError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except (ValueError, OSError, ModuleNotFoundError, MemoryError) as err:
        raised_by_os = isinstance(err, OSError) and err.errno is not None
        print(f"error: {_os_error_message(err) if raised_by_os else err}", file=sys.stderr)  # type: ignore[arg-type]
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0
