"""How the robot looks: the colour of its cover parts and of the background, and the colour forms accepted.

:class:`Appearance` is a frozen dataclass that validates itself;
:func:`parse_color` reads the colour forms the command line accepts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ICUB_RED: tuple[float, float, float] = (0.635, 0.137, 0.114)
"""The colour of the iCub's cover parts in icub-models."""

COLORS: dict[str, tuple[float, float, float]] = {
    "red": ICUB_RED,
    "blue": (0.114, 0.224, 0.735),
    "green": (0.137, 0.55, 0.18),
    "yellow": (0.9, 0.78, 0.1),
    "black": (0.08, 0.08, 0.08),
    "white": (0.9, 0.9, 0.9),
    "skin": (0.87, 0.66, 0.52),
}
"""Named cover colours (RGB in [0, 1]) accepted by :func:`parse_color`."""


def parse_color(value: str | Sequence[float]) -> tuple[float, float, float]:
    """A colour from a name in :data:`COLORS`, ``"#rrggbb"``, ``"r,g,b"`` or an RGB sequence.

    Components given as numbers may be in [0, 1] or, if any exceeds 1, in [0, 255].
    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text in COLORS:
            return COLORS[text]
        if text.startswith("#") and len(text) == 7:
            try:
                return tuple(int(text[i : i + 2], 16) / 255.0 for i in (1, 3, 5))  # type: ignore[return-value]
            except ValueError:
                pass
        elif "," in text:
            try:
                return parse_color([float(p) for p in text.split(",")])
            except ValueError:
                pass
        raise ValueError(f"unknown colour {value!r}: use one of {', '.join(COLORS)}, '#rrggbb' or 'r,g,b'")
    rgb = [float(v) for v in value]
    if len(rgb) != 3 or not all(np.isfinite(rgb)) or min(rgb) < 0:
        raise ValueError(f"a colour has 3 non-negative components, got {value!r}")
    scale = 255.0 if max(rgb) > 1.0 else 1.0
    if max(rgb) > 255.0:
        raise ValueError(f"colour components must be in [0, 1] or [0, 255], got {value!r}")
    return tuple(c / scale for c in rgb)  # type: ignore[return-value]


@dataclass(frozen=True)
class Appearance:
    """How the robot looks: the colour of its cover parts and the background (RGB in [0, 1])."""

    color: tuple[float, float, float] = ICUB_RED
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "color", parse_color(self.color))
        object.__setattr__(self, "background", parse_color(self.background))
