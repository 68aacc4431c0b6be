"""A setting's knob: its command-line flag, help and checks, kept as the dataclass field's metadata.

The ground floor of the package (only the standard library): every layer's
settings are declared with it, the experiment's config sections and the
settings of the commands alike (``LiveConfig``, ``BenchConfig``,
``VAEConfig``, the options of the tool commands). A section of
:class:`~mirror_imitation.experiment.config.ExperimentConfig` declares each field once::

    t: int = field(default=100, metadata=knob("--t", help="pairs to collect in phase 1", minimum=1))

and everything else is read from there: the flat name presets and studies
use (:func:`flat_fields`), the command-line option (``mirror_imitation.cli.options``
builds it with the field's default in its help), the generic checks of
simple fields (:func:`check_knobs`: whole numbers, numbers, switches,
choices), and whether a field joined after configs were first hashed
(``later``: left out of the hash at its default, :func:`later_defaults`).
Checks that need more (a registry, a spec parser) stay in the section's
``__post_init__``.
"""

from __future__ import annotations

import functools
import math
import typing
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import MISSING, Field, dataclass, fields
from typing import Any

KNOB = "mirror_imitation.knob"
"""The key of a field's :class:`Knob` in its dataclass metadata."""


@dataclass(frozen=True)
class Knob:
    """What a config field needs beyond its type and default: the rest of its definition.

    ``flag`` is its command-line option (None: settable in files, presets
    and studies only); ``name`` its flat name (default: the field's name);
    ``help`` says what it does, without its default (shown from the field);
    ``unset`` says what a default of None means; ``parse`` turns the
    option's text into a value (default: ``int`` or ``float`` after the
    field's type, else the text); ``choices`` and ``minimum`` limit the value
    (``positive``: a number above 0), or ``check`` (value -> value, raising
    ValueError) replaces those generic checks; ``metavar`` names the value in
    the help; ``later`` marks a field added after configs were first hashed.
    A ``bool`` field's flag is a switch that sets the opposite of its default.
    """

    flag: str | None
    help: str
    name: str | None = None
    unset: str | None = None
    parse: Callable[[str], Any] | None = None
    choices: Collection[str] | None = None
    minimum: int | None = None
    positive: bool = False
    check: Callable[[Any], Any] | None = None
    metavar: str | None = None
    later: bool = False
    maximum: float | None = None
    inverted: bool = False
    option_default: bool = False
    required: bool = False
    nargs: str | None = None


def knob(
    flag: str | None,
    *,
    help: str,
    name: str | None = None,
    unset: str | None = None,
    parse: Callable[[str], Any] | None = None,
    choices: Collection[str] | None = None,
    minimum: int | None = None,
    positive: bool = False,
    check: Callable[[Any], Any] | None = None,
    metavar: str | None = None,
    later: bool = False,
    maximum: float | None = None,
    inverted: bool = False,
    option_default: bool = False,
    required: bool = False,
    nargs: str | None = None,
) -> dict[str, Knob]:
    """The ``metadata=`` of a setting's field: its :class:`Knob` (see there for each argument)."""
    if flag is not None and not (flag.startswith("--") or flag.isidentifier()):
        raise ValueError(f"a knob's flag starts with '--' (or is a positional's name), got {flag!r}")
    if "default" in help:
        raise ValueError(f"the help of {flag or name} names a default; it is shown from the field: {help!r}")
    spec = Knob(
        flag,
        help,
        name,
        unset,
        parse,
        choices,
        minimum,
        positive,
        check,
        metavar,
        later,
        maximum,
        inverted,
        option_default,
        required,
        nargs,
    )
    return {KNOB: spec}


def default_of(cls: type, name: str) -> Any:
    """The default of field ``name`` of dataclass ``cls`` (so another setting can share it, not repeat it)."""
    for f in fields(cls):
        if f.name == name:
            if f.default is MISSING:
                raise ValueError(f"{cls.__name__}.{name} has no plain default")
            return f.default
    raise ValueError(f"{cls.__name__} has no field {name!r}")


def knob_of(f: Field[Any]) -> Knob | None:
    """The :class:`Knob` of a dataclass field, or None for a field without one."""
    found = f.metadata.get(KNOB)
    return found if isinstance(found, Knob) else None


@dataclass(frozen=True)
class Setting:
    """One knob of one section: where it lives, its flat name, type and default."""

    section: str
    field: str
    name: str
    type: Any
    default: Any
    knob: Knob


@functools.cache
def _settings_of(section: str, cls: type) -> tuple[Setting, ...]:
    hints = typing.get_type_hints(cls)
    found = []
    for f in fields(cls):
        spec = knob_of(f)
        if spec is not None:
            found.append(Setting(section, f.name, spec.name or f.name, hints[f.name], f.default, spec))
    return tuple(found)


def settings(sections: Mapping[str, type]) -> Iterator[Setting]:
    """Every field with a knob of the ``sections`` (name -> dataclass), in declaration order."""
    for section, cls in sections.items():
        yield from _settings_of(section, cls)


def flat_fields(sections: Mapping[str, type]) -> dict[str, tuple[str, str]]:
    """Flat name -> (section, field) of every knob; a name used twice is an error."""
    found: dict[str, tuple[str, str]] = {}
    for s in settings(sections):
        if s.name in found:
            raise ValueError(f"the flat name {s.name!r} is used by {found[s.name]} and {(s.section, s.field)}")
        found[s.name] = (s.section, s.field)
    return found


def later_defaults(sections: Mapping[str, type]) -> dict[str, dict[str, Any]]:
    """Section -> {field: default} of the knobs marked ``later`` (left out of config hashes at their default)."""
    found: dict[str, dict[str, Any]] = {}
    for s in settings(sections):
        if s.knob.later:
            found.setdefault(s.section, {})[s.field] = s.default
    return found


def check_int(section: str, name: str, value: object, minimum: int | None = None, maximum: float | None = None) -> int:
    """``value`` as a whole number in [``minimum``, ``maximum``], or a ValueError naming ``section.name``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{section}.{name} must be a whole number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{section}.{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{section}.{name} must be <= {maximum:g}, got {value!r}")
    return int(value)


def finite_number(value: object) -> bool:
    """Whether ``value`` is an int or float a float can hold finitely (an integer of 400 digits is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def shown(value: object) -> str:
    """``repr(value)``, or for an integer too large for a float, how many digits it has."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 1024:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    return repr(value)


def check_number(
    section: str,
    name: str,
    value: object,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    """``value`` as a finite float >= 0 (> 0 if ``positive``; within ``minimum``, ``maximum`` if given),
    or a ValueError naming ``section.name``."""
    if not finite_number(value):
        raise ValueError(f"{section}.{name} must be a finite number, got {shown(value)}")
    if positive and value <= 0:
        raise ValueError(f"{section}.{name} must be > 0, got {value!r}")
    if value < 0:
        raise ValueError(f"{section}.{name} must be >= 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{section}.{name} must be >= {minimum:g}, got {value!r}")
    if maximum is not None and value > maximum:
        lowest = f"{minimum:g}" if minimum is not None else "above 0" if positive else "0"
        raise ValueError(f"{section}.{name} must be <= {maximum:g} (from {lowest} to {maximum:g}), got {value!r}")
    return float(value)


def check_bool(section: str, name: str, value: object) -> bool:
    """``value`` if it is true or false, else a ValueError naming ``section.name``."""
    if not isinstance(value, bool):
        raise ValueError(f"{section}.{name} must be true or false, got {value!r}")
    return value


def check_choice(section: str, name: str, value: object, choices: Collection[str]) -> str:
    """``value`` if it is one of ``choices``, else a ValueError naming ``section.name`` and the choices."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{section}.{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def check_knobs(obj: object, section: str) -> None:
    """Check (and normalise: an int number becomes a float) the simple knobs of a frozen section ``obj``.

    A knob's own ``check`` runs if it has one; else a knob with ``choices``
    must be one of them, and an ``int``, ``float`` or ``bool`` field must be
    one (with ``minimum``, ``maximum``, ``positive``; an ``int | None`` or
    ``float | None`` field may also be None). Other fields are left to the
    section's own ``__post_init__``.
    """
    for s in settings({section: type(obj)}):
        value = getattr(obj, s.field)
        kind = optional_of(s.type)
        if s.knob.check is not None:
            object.__setattr__(obj, s.field, s.knob.check(value))
        elif s.knob.choices is not None:
            check_choice(section, s.field, value, tuple(s.knob.choices))
        elif kind is not s.type and value is None:
            continue
        elif kind is bool:
            check_bool(section, s.field, value)
        elif kind is int:
            check_int(section, s.field, value, s.knob.minimum, s.knob.maximum)
        elif kind is float:
            number = check_number(
                section, s.field, value, positive=s.knob.positive, minimum=s.knob.minimum, maximum=s.knob.maximum
            )
            object.__setattr__(obj, s.field, number)


def optional_of(hint: Any) -> Any:
    """``int`` of ``int | None`` (likewise ``float``, ``str``, ``bool``); any other type hint as it is."""
    args = typing.get_args(hint)
    if len(args) == 2 and type(None) in args:
        inner = next(a for a in args if a is not type(None))
        if inner in (int, float, str, bool):
            return inner
    return hint


def parse_floats3(text: str) -> tuple[float, float, float]:
    """``"x,y,z"`` as three floats (metres), or a ValueError that shows the expected form."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ValueError(f"expected x,y,z in metres (e.g. 0,0.1,0), got {text!r}")
    return values  # type: ignore[return-value]
