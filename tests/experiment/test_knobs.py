"""A config field's knob: flat names, later defaults and generic checks read from the field's metadata."""

from dataclasses import dataclass, field, fields

import pytest

from mirror_imitation.experiment.config import FIELDS, LATER_DEFAULTS, SECTIONS
from mirror_imitation.knobs import (
    check_knobs,
    flat_fields,
    knob,
    knob_of,
    later_defaults,
    parse_floats3,
    settings,
)


@dataclass(frozen=True)
class Toy:
    """A section with one knob of each kind the generic checks know."""

    n: int = field(default=3, metadata=knob("--n", help="a count", minimum=1))
    x: float = field(default=0.5, metadata=knob("--x", help="a number", positive=True, later=True))
    on: bool = field(default=False, metadata=knob("--on", help="a switch"))
    kind: str = field(default="a", metadata=knob("--kind", help="a choice", choices=("a", "b"), name="toy_kind"))
    free: str = "anything"

    def __post_init__(self) -> None:
        check_knobs(self, "toy")


def test_flat_names_and_later_defaults_come_from_the_metadata() -> None:
    assert flat_fields({"toy": Toy}) == {
        "n": ("toy", "n"),
        "x": ("toy", "x"),
        "on": ("toy", "on"),
        "toy_kind": ("toy", "kind"),
    }
    assert later_defaults({"toy": Toy}) == {"toy": {"x": 0.5}}
    assert knob_of(Toy.__dataclass_fields__["free"]) is None
    assert [s.type for s in settings({"toy": Toy})] == [int, float, bool, str]
    assert FIELDS == flat_fields(SECTIONS) and LATER_DEFAULTS == later_defaults(SECTIONS)
    assert {"body", "posture_model", "twin_scene", "dataset_n"} <= set(FIELDS)


def test_a_flat_name_used_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="flat name 'n' is used by"):
        flat_fields({"one": Toy, "two": Toy})


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n": 0}, r"toy.n must be >= 1, got 0"),
        ({"n": 2.5}, r"toy.n must be a whole number"),
        ({"x": 0}, r"toy.x must be > 0"),
        ({"x": float("nan")}, r"toy.x must be a finite number"),
        ({"on": 1}, r"toy.on must be true or false"),
        ({"kind": "c"}, r"toy.kind must be one of a, b, got 'c'"),
    ],
)
def test_the_generic_checks_name_the_field(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Toy(**changes)


def test_a_whole_number_for_a_float_knob_becomes_a_float() -> None:
    toy = Toy(x=2)
    assert toy.x == 2.0 and isinstance(toy.x, float)


def test_a_flag_starts_with_two_dashes() -> None:
    with pytest.raises(ValueError, match="starts with '--'"):
        knob("-n", help="a count")


def test_parse_floats3() -> None:
    assert parse_floats3("0,0.1,-2") == (0.0, 0.1, -2.0)
    with pytest.raises(ValueError, match="expected x,y,z in metres"):
        parse_floats3("0,1")


def test_every_field_of_every_section_has_a_knob() -> None:
    """A field without one would have no flat name, no option, and (added later) would change older hashes."""
    bare = [f"{name}.{f.name}" for name, cls in SECTIONS.items() for f in fields(cls) if knob_of(f) is None]
    assert bare == [], f"give these fields metadata=knob(...) in experiment/config.py: {bare}"
