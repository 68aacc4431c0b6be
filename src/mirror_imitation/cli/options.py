"""Command-line options generated from the config's knobs, and the argument fix-ups every command shares.

Each field of :class:`~mirror_imitation.experiment.config.ExperimentConfig`'s
sections that has a flag becomes one option (:func:`add_config_options`),
with its help, its default shown from the field, its choices and value
parser; :func:`config_overrides` turns the parsed options back into flat
overrides. An option's ``dest`` is the field's flat name.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from mirror_imitation.experiment.config import SECTIONS
from mirror_imitation.experiment.knobs import Setting, parse_floats3, settings

VALUE_OPTIONS = ("--posture", "--camera-offset")
"""Options whose value may start with '-' (a negative first number): joined to it as --opt=VALUE."""

_NEGATIVE_NUMBER = re.compile(r"^-[0-9.]")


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


def as_option_type(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """``parse`` for argparse: its ValueError becomes the option's usage error, with the message as it is."""

    def option_type(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from err

    option_type.__name__ = getattr(parse, "__name__", "value")
    return option_type


floats3 = as_option_type(parse_floats3)
"""The argparse type of an x,y,z option in metres."""


def _shown(value: object) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return ",".join(_shown(v) for v in value)
    return str(value)


def _help(s: Setting) -> str:
    text = s.knob.help
    if s.type is not bool:
        default = s.knob.unset if s.default is None else _shown(s.default)
        if default is not None:
            text = f"{text[:-1]}; default: {default})" if text.endswith(")") else f"{text} (default: {default})"
    return text.replace("%", "%%")


def _option(s: Setting) -> dict[str, Any]:
    """The keywords of ``add_argument`` for one knob; its default is None (so only given options override)."""
    kwargs: dict[str, Any] = {"dest": s.name, "default": None, "help": _help(s)}
    if s.type is bool:
        kwargs["action"] = "store_false" if s.default else "store_true"
        return kwargs
    if s.knob.parse is not None:
        kwargs["type"] = as_option_type(s.knob.parse)
    elif s.type in (int, float):
        kwargs["type"] = s.type
    if s.knob.choices is not None:
        kwargs["choices"] = s.knob.choices
    metavar = s.knob.metavar or {int: "N", float: "X"}.get(s.type)
    if metavar is not None and s.knob.choices is None:
        kwargs["metavar"] = metavar
    return kwargs


def add_config_options(parser: argparse.ArgumentParser, sections: Mapping[str, type] = SECTIONS) -> None:
    """One option for each knob with a flag of the config ``sections`` (default: the experiment's)."""
    for s in settings(sections):
        if s.knob.flag is not None:
            parser.add_argument(s.knob.flag, **_option(s))


def _given(args: argparse.Namespace, sections: Mapping[str, type]) -> list[Setting]:
    return [s for s in settings(sections) if s.knob.flag is not None and getattr(args, s.name, None) is not None]


def config_overrides(args: argparse.Namespace, sections: Mapping[str, type] = SECTIONS) -> dict[str, Any]:
    """The knobs given on the command line, as flat overrides (``{"t": 50, "body": "mujoco-icub"}``)."""
    return {s.name: getattr(args, s.name) for s in _given(args, sections)}


def name_the_option(err: ValueError, args: argparse.Namespace, sections: Mapping[str, type] = SECTIONS) -> ValueError:
    """``err`` with the option beside the config field it starts with (``phase1.seed (--seed) must ...``).

    Only knobs given on the command line are named: a bad value read from a file names no option.
    """
    text = str(err)
    for s in _given(args, sections):
        for key in (f"{s.section}.{s.field}", s.name):
            if text.startswith(f"{key} ") and not text.startswith(f"{key} ("):
                return ValueError(f"{key} ({s.knob.flag}){text[len(key) :]}")
    return err


def given_config_flags(args: argparse.Namespace, sections: Mapping[str, type] = SECTIONS) -> list[str]:
    """The flags of the knobs given on the command line (``["--t", "--no-mirror"]``), for messages."""
    return [str(s.knob.flag) for s in _given(args, sections)]


def flag_of(name: str, sections: Mapping[str, type] = SECTIONS) -> str | None:
    """The flag of the knob with flat name ``name`` (``postures_file`` -> ``--postures``), or None if it has none."""
    found = [s.knob.flag for s in settings(sections) if s.name == name]
    return found[0] if found else None
