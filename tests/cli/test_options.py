"""The command-line options: generated from the settings' knobs, and none lost (tests/data/cli_options.json).

The snapshot was taken from the hand-written parsers, before the options of
``run`` and then of every other command were generated from the field
metadata of their settings; it proves no option was lost or changed on the
way (its ``type`` was recorded just before the second step). New options
may be added; to record them, rerun ``python tests/cli/test_options.py``.
The changes made on purpose are in :data:`CHANGED_ON_PURPOSE`.
"""

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from mirror_imitation.cli import build_parser
from mirror_imitation.cli.options import (
    add_config_options,
    add_options,
    config_overrides,
    flag_of,
    given_config_flags,
    option_values,
)
from mirror_imitation.experiment.config import SECTIONS
from mirror_imitation.knobs import knob, settings

SNAPSHOT = Path(__file__).resolve().parent.parent / "data" / "cli_options.json"

CHANGED_ON_PURPOSE: dict[str, dict[str, Any]] = {
    # issue 25: --perception-batch arrived as text; the list options of bench are parsed by the option itself
    "live --perception-batch": {"type": "int"},
    "bench --batch-sizes": {"type": "parse_ints"},
    "bench --workers": {"type": "parse_ints"},
    "bench --bodies": {"type": "parse_list"},
    "bench --encoders": {"type": "parse_list"},
    "bench --rules": {"type": "parse_list"},
}
"""Option -> what of its snapshot changed on purpose, and to what."""

COMMON = {"-h", "--help", "-v", "--verbose", "-q", "--quiet"}
"""The options every command has (the parser's own, and the log level)."""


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
        if now[cmd][opt] != {**old, **CHANGED_ON_PURPOSE.get(f"{cmd} {opt}", {})}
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


def _knob_settings() -> dict[str, dict[str, Any]]:
    """Each command's settings: option -> the knob's Setting, found through the parser's actions."""
    from mirror_imitation.apps.bench.config import BenchConfig
    from mirror_imitation.apps.live.settings import LiveConfig, ServeOptions
    from mirror_imitation.cli.live import LiveOptions
    from mirror_imitation.cli.run import RunOptions
    from mirror_imitation.cli.tools import (
        BenchFile,
        DatasetOptions,
        EncodeOptions,
        ExportOptions,
        RenderOptions,
        TrainVaeFiles,
    )
    from mirror_imitation.posture.vae import VAEConfig

    run = [SECTIONS, {"run": RunOptions}]
    of = {
        "run": run,
        "live": [*run, {"live": LiveConfig}, {"live": LiveOptions}, {"serve": ServeOptions}],
        "render": [{"render": RenderOptions}],
        "dataset": [{"dataset": DatasetOptions}],
        "train-vae": [{"train-vae": TrainVaeFiles}, {"vae": VAEConfig}],
        "encode": [{"encode": EncodeOptions}],
        "bench": [{"bench": BenchFile}, {"bench": BenchConfig}],
        "export": [{"export": ExportOptions}],
    }
    return {
        cmd: {str(s.knob.flag): s for group in groups for s in settings(group) if s.knob.flag is not None}
        for cmd, groups in of.items()
    }


def test_every_option_of_every_command_but_study_comes_from_a_knob() -> None:
    subs = _subparsers(build_parser())
    for cmd, knobs in _knob_settings().items():
        flags = {o for a in subs[cmd]._actions for o in (a.option_strings or [a.dest])} - COMMON
        assert flags == set(knobs) - ({"--no-cache"} if cmd == "live" else set()), cmd


def test_no_option_of_any_command_writes_its_default_twice() -> None:
    repeated = [
        f"{cmd} {flag}"
        for cmd, knobs in _knob_settings().items()
        for flag, s in knobs.items()
        if "default" in s.knob.help
    ]
    assert repeated == []
    subs = _subparsers(build_parser())
    for cmd in _knob_settings():
        text = " ".join(subs[cmd].format_help().split())
        assert "%(default)" not in text and "(default " not in text, cmd
    with pytest.raises(ValueError, match="names a default"):
        knob("--x", help="a number (default 3)")


def test_no_two_options_of_a_command_share_a_dest() -> None:
    for cmd, sub in _subparsers(build_parser()).items():
        dests = [a.dest for a in sub._actions if a.dest != "help"]
        assert len(dests) == len(set(dests)), cmd


def test_live_options_become_its_settings_with_the_renames_in_the_knobs() -> None:
    from mirror_imitation.apps.live.settings import LiveConfig, ServeOptions

    live = _subparsers(build_parser())["live"]
    args = live.parse_args(["--hold", "0.5", "--render-in-thread", "--no-showcase", "--perception-batch", "4"])
    assert option_values(args, LiveConfig, "live") == {
        "hold_s": 0.5,
        "render_process": False,
        "showcase": False,
        "perception_batch": 4,
        "game": False,
    }
    assert option_values(live.parse_args([]), LiveConfig, "live") == {"render_process": True, "game": False}
    assert option_values(live.parse_args(["--exit-when-done"]), ServeOptions, "serve") == {
        "host": "127.0.0.1",
        "port": 8765,
        "stay": False,
    }
    help_text = " ".join(live.format_help().split())
    assert "seconds the twin holds each test posture (default: 2)" in help_text
    with pytest.raises(ValueError, match="must be <= 64"):
        LiveConfig(perception_batch=1000)


def test_a_dataclass_makes_options_of_every_kind() -> None:
    @dataclass(frozen=True)
    class Toy:
        files: tuple[str, ...] = field(default=(), metadata=knob("files", help="inputs", nargs="+"))
        n: int = field(default=3, metadata=knob("--n", help="a count", option_default=True))
        off: bool = field(default=True, metadata=knob("--off", help="turn it off"))
        flip: bool = field(default=True, metadata=knob("--in-thread", help="inverted", inverted=True))
        out: str = field(default="", metadata=knob("--out", help="a file", required=True))

    parser = argparse.ArgumentParser()
    add_options(parser, Toy, "toy")
    args = parser.parse_args(["a", "b", "--off", "--in-thread", "--out", "x"])
    assert option_values(args, Toy, "toy") == {"files": ("a", "b"), "n": 3, "off": False, "flip": False, "out": "x"}
    assert option_values(parser.parse_args(["a", "--out", "x"]), Toy, "toy") == {"files": ("a",), "n": 3, "out": "x"}
    assert " ".join(parser.format_help().split()).count("(default: 3)") == 1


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
