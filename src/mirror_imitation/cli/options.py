"""Command-line options generated from the settings' knobs, and the argument fix-ups every command shares.

Every option of every command is a field with a
:func:`~mirror_imitation.knobs.knob`: of
:class:`~mirror_imitation.experiment.config.ExperimentConfig`'s sections
(:func:`add_config_options`; :func:`config_overrides` turns the parsed
options back into flat overrides), or of a command's own settings, such as
``LiveConfig`` or ``BenchConfig`` (:func:`add_options`; :func:`option_values`
and :func:`build_from` turn the parsed options back into the dataclass).
Each option gets its help, its default shown from the field, its choices
and value parser. An option's ``dest`` is the field's flat name.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from mirror_imitation.experiment.config import SECTIONS
from mirror_imitation.knobs import Setting, optional_of, parse_floats3, settings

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
    """The knob's help with its default shown from the field (``unset`` for None or empty; none if required)."""
    text = s.knob.help
    if s.type is not bool and not s.knob.required:
        empty = s.default is None or s.default in ((), "")
        default = s.knob.unset if empty else _shown(s.default)
        if s.knob.nargs is not None and isinstance(s.default, tuple) and not empty:
            default = " ".join(_shown(v) for v in s.default)
        if default is not None:
            text = f"{text[:-1]}; default: {default})" if text.endswith(")") else f"{text} (default: {default})"
    return text.replace("%", "%%")


def _switch(s: Setting) -> bool:
    """The value a bool knob's switch stores when given: it sets the field to the opposite of its default."""
    return s.default if s.knob.inverted else not s.default


def _option(s: Setting) -> dict[str, Any]:
    """The keywords of ``add_argument`` for one knob.

    Its default is None (so only given options override), or with
    ``option_default`` the field's default (as the switch of an inverted bool stores it).
    """
    default = s.default if s.knob.option_default else None
    kwargs: dict[str, Any] = {"default": default, "help": _help(s)}
    if s.knob.flag is not None and s.knob.flag.startswith("-"):
        kwargs["dest"] = s.name
    elif s.knob.flag != s.name:
        raise ValueError(f"the positional {s.knob.flag!r} must have its field's flat name {s.name!r}")
    if s.type is bool:
        stored = _switch(s)
        kwargs["action"] = "store_true" if stored else "store_false"
        if s.knob.option_default:
            kwargs["default"] = not stored
        return kwargs
    kind = optional_of(s.type)
    if s.knob.parse is not None:
        kwargs["type"] = as_option_type(s.knob.parse)
    elif kind in (int, float):
        kwargs["type"] = kind
    if s.knob.choices is not None:
        kwargs["choices"] = s.knob.choices
    metavar = s.knob.metavar or {int: "N", float: "X"}.get(kind)
    if metavar is not None and s.knob.choices is None:
        kwargs["metavar"] = metavar
    if s.knob.required:
        kwargs["required"] = True
    if s.knob.nargs is not None:
        kwargs["nargs"] = s.knob.nargs
    return kwargs


def _add(parser: argparse.ArgumentParser, s: Setting) -> None:
    kwargs = _option(s)
    if s.knob.flag is not None and not s.knob.flag.startswith("-"):
        kwargs.pop("required", None)
    parser.add_argument(str(s.knob.flag), **kwargs)


def add_options(parser: argparse.ArgumentParser, cls: type, section: str, *, skip: Sequence[str] = ()) -> None:
    """One option for each knob with a flag of the dataclass ``cls`` (whose errors name it ``section``),
    but those of the fields in ``skip``."""
    for s in settings({section: cls}):
        if s.knob.flag is not None and s.field not in skip:
            _add(parser, s)


def option_values(args: argparse.Namespace, cls: type, section: str) -> dict[str, Any]:
    """Field -> value of the knobs of ``cls`` given on the command line (or held at their default by
    ``option_default``): a list of ``nargs`` as a tuple, an inverted switch as the field's value."""
    found: dict[str, Any] = {}
    for s in settings({section: cls}):
        value = getattr(args, s.name, None) if s.knob.flag is not None else None
        if value is None:
            continue
        if s.knob.nargs is not None:
            value = tuple(value)
        if s.knob.inverted:
            value = not value
        found[s.field] = value
    return found


def build_from(args: argparse.Namespace, cls: type, section: str, **fixed: Any) -> Any:
    """``cls`` of the options given (:func:`option_values`) and ``fixed``; an error of a value that an
    option gave names the option (:func:`name_the_option`)."""
    try:
        return cls(**{**option_values(args, cls, section), **fixed})
    except ValueError as err:
        raise name_the_option(err, args, {section: cls}) from err


def add_config_options(parser: argparse.ArgumentParser, sections: Mapping[str, type] = SECTIONS) -> None:
    """One option for each knob with a flag of the config ``sections`` (default: the experiment's)."""
    for s in settings(sections):
        if s.knob.flag is not None:
            _add(parser, s)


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
