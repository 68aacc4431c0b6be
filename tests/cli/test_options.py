"""The command-line options: generated from the config's knobs, and none lost (tests/data/cli_options.json).

The snapshot was taken from the hand-written parser before the options of
``run``, ``live`` and ``study`` were generated from the config's field
metadata; it proves no option was lost or changed on the way. New options
may be added; to record them, rerun ``python tests/cli/test_options.py``.
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from mirror_imitation.cli import build_parser
from mirror_imitation.cli.options import add_config_options, config_overrides, flag_of, given_config_flags
from mirror_imitation.experiment.config import SECTIONS
from mirror_imitation.experiment.knobs import settings

SNAPSHOT = Path(__file__).resolve().parent.parent / "data" / "cli_options.json"


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(actions[0].choices) if actions else {}


def _describe(action: argparse.Action) -> dict[str, Any]:
    return json.loads(
        json.dumps(
            {
                "kind": type(action).__name__,
                "type": getattr(action.type, "__name__", None),
                "default": action.default,
                "choices": sorted(action.choices) if action.choices is not None else None,
                "nargs": action.nargs,
                "required": action.required,
            }
        )
    )


def options() -> dict[str, dict[str, dict[str, Any]]]:
    """Each subcommand's options (the positionals under their dest) and how each behaves."""
    found: dict[str, dict[str, dict[str, Any]]] = {}
    for name, sub in sorted(_subparsers(build_parser()).items()):
        found[name] = {}
        for action in sub._actions:
            for option in action.option_strings or [action.dest]:
                found[name][option] = _describe(action)
    return found


def test_no_option_was_lost_or_changed() -> None:
    before = json.loads(SNAPSHOT.read_text(encoding="utf-8"))
    now = options()
    assert sorted(set(before) - set(now)) == [], "subcommands were lost"
    lost = [f"{cmd} {opt}" for cmd, opts in before.items() for opt in opts if opt not in now[cmd]]
    assert lost == [], f"options were lost: {lost}"
    changed = {
        f"{cmd} {opt}": (old, now[cmd][opt])
        for cmd, opts in before.items()
        for opt, old in opts.items()
        if now[cmd][opt] != old
    }
    assert changed == {}, f"options changed (before, now): {changed}"


if __name__ == "__main__":
    old = json.loads(SNAPSHOT.read_text(encoding="utf-8")) if SNAPSHOT.exists() else {}
    merged = {cmd: {**old.get(cmd, {}), **opts} for cmd, opts in options().items()}
    SNAPSHOT.write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {SNAPSHOT}", file=sys.stderr)


def test_the_config_options_are_generated_from_the_knobs() -> None:
    parser = argparse.ArgumentParser()
    add_config_options(parser)
    flags = {o for a in parser._actions for o in a.option_strings} - {"-h", "--help"}
    assert flags == {str(s.knob.flag) for s in settings(SECTIONS) if s.knob.flag}
    run = _subparsers(build_parser())["run"]
    assert flags <= {o for a in run._actions for o in a.option_strings}
    help_text = " ".join(run.format_help().split())
    assert "number of pairs to collect (default: 100)" in help_text
    assert "(the authors' code used 50; default: d)" in help_text


def test_no_knob_repeats_its_default_in_its_help() -> None:
    repeated = [s.knob.flag for s in settings(SECTIONS) if "default" in s.knob.help]
    assert repeated == []


def test_parsed_options_become_flat_overrides() -> None:
    parser = argparse.ArgumentParser()
    add_config_options(parser)
    args = parser.parse_args(["--t", "7", "--no-mirror", "--camera-offset=0,-0.1,0", "--twin-scene", "room"])
    assert config_overrides(args) == {"t": 7, "mirror": False, "camera_offset": (0.0, -0.1, 0.0), "twin_scene": "room"}
    assert given_config_flags(args) == ["--t", "--no-mirror", "--camera-offset", "--twin-scene"]
    assert config_overrides(parser.parse_args([])) == {}
    assert (flag_of("postures_file"), flag_of("mirror"), flag_of("dataset_n"), flag_of("nope")) == (
        "--postures",
        "--no-mirror",
        None,
        None,
    )


def test_every_run_knob_is_in_the_options_page() -> None:
    page = (Path(__file__).resolve().parents[2] / "docs" / "knobs.md").read_text(encoding="utf-8")
    missing = [s.knob.flag for s in settings(SECTIONS) if s.knob.flag and f"`{s.knob.flag}" not in page]
    assert missing == [], f"docs/knobs.md does not list {missing}"
