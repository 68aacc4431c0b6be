"""A study spec: presets x a grid of config overrides x conditions x seeds, each cell an ordinary run config.

A spec is a small TOML file::

    name = "fig3-t"
    presets = ["paper", "best-vit"]
    seeds = "0-4"                 # or a list: [0, 1, 2, 3, 4]
    [fixed]                       # overrides of every cell (flat config names)
    split = "test"
    [pinned.paper]                # overrides of one preset's cells only (what it was
    t = 100                       #   when the study was measured), over [fixed]
    [grid]                        # every combination of these values
    t = [10, 25, 50, 100, 200, 400]
    [conditions.red]              # named conditions (optional; default: one, "default")
    [conditions.blue]
    color = "blue"

or the same inline (``--grid t=10,25,50 --seeds 0-4 --preset paper``). Every
cell is validated as an :class:`~mirror_imitation.experiment.config.ExperimentConfig`
before any work starts, so an unknown knob or a value the config rejects
fails at once, naming the cell.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mirror_imitation.experiment.config import FIELDS, PRESETS, ExperimentConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SEED_RANGE = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")
MAX_SEEDS = 1000
"""The most seeds a study may give (a range is checked before it is expanded)."""
MAX_CELLS = 10_000
"""The most cells a study may have (presets x conditions x grid points x seeds), checked before any is made."""
SEEDS_HELP = "'A-B', 'a,b,c' or a non-empty list of whole numbers >= 0"


def parse_seeds(value: object) -> tuple[int, ...]:
    """Seeds from ``"0-4"``, ``"0,2,5"``, a list of ints or one int; the error names ``seeds`` and says what to give."""
    if isinstance(value, bool):
        raise ValueError(f"seeds must be {SEEDS_HELP}, got {value!r}")
    if isinstance(value, int):
        return parse_seeds([value])
    if isinstance(value, str):
        match = SEED_RANGE.match(value)
        if match:
            lo, hi = int(match.group(1)), int(match.group(2))
            if hi < lo:
                raise ValueError(f"seed range {value!r} runs backwards; write it low-high, e.g. {hi}-{lo}")
            if hi - lo + 1 > MAX_SEEDS:
                raise ValueError(
                    f"seeds {value!r} gives {hi - lo + 1} seeds; a study takes at most {MAX_SEEDS}: give a shorter range"
                )
            return tuple(range(lo, hi + 1))
        try:
            numbers = [int(v) for v in value.split(",") if v.strip()]
        except ValueError as err:
            raise ValueError(f"seeds must be {SEEDS_HELP}, got {value!r}") from err
        return parse_seeds(numbers)
    if isinstance(value, Sequence) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        negative = [v for v in value if v < 0]
        if negative:
            raise ValueError(f"seeds must be whole numbers >= 0, got {negative[0]}; e.g. seeds = [0, 1, 2]")
        if len(set(value)) != len(value):
            raise ValueError(f"seeds repeat: {list(value)}")
        if len(value) > MAX_SEEDS:
            raise ValueError(f"seeds gives {len(value)} seeds; a study takes at most {MAX_SEEDS}")
        return tuple(value)
    raise ValueError(f"seeds must be {SEEDS_HELP}, got {value!r}")


def _kind(value: object) -> str:
    """How a message names a value's type: ``a list``, ``an int``, ..."""
    name = {list: "list", tuple: "list", dict: "table", str: "string", int: "whole number", float: "number"}.get(
        type(value), type(value).__name__
    )
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name} ({value!r})"


def _table(data: Mapping[str, Any], key: str, expected: str) -> Mapping[str, Any]:
    """``data[key]`` (empty if absent), which must be a table; the error names the field and what it expects."""
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ValueError(f"study field {key!r} must be {expected}; got {_kind(value)}")
    return value


def parse_value(text: str) -> Any:
    """A command-line value: true/false, a number, a comma list (a tuple), else the text itself."""
    text = text.strip()
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    if "," in text:
        return tuple(parse_value(p) for p in text.split(","))
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_assignment(text: str) -> tuple[str, str]:
    """``knob=value`` as (knob, value text)."""
    knob, sep, value = text.partition("=")
    if not sep or not knob.strip() or not value.strip():
        raise ValueError(f"expected knob=value (e.g. t=10,25,50), got {text!r}")
    return knob.strip(), value.strip()


@dataclass(frozen=True)
class Cell:
    """One cell of a study: a preset, a grid point, a condition and a seed, and the config they make."""

    preset: str
    condition: str
    point: tuple[tuple[str, Any], ...]
    seed: int
    config: ExperimentConfig

    @property
    def id(self) -> str:
        """The cell's id: its config's hash."""
        return self.config.config_hash()

    @property
    def group(self) -> tuple[str, str, tuple[tuple[str, Any], ...]]:
        """What the cell's seeds are averaged over: (preset, condition, grid point)."""
        return self.preset, self.condition, self.point


@dataclass(frozen=True)
class StudySpec:
    """A parsed study spec (see the module docstring)."""

    name: str
    presets: tuple[str, ...]
    seeds: tuple[int, ...]
    grid: dict[str, tuple[Any, ...]]
    conditions: dict[str, dict[str, Any]] = field(default_factory=lambda: {"default": {}})
    fixed: dict[str, Any] = field(default_factory=dict)
    pinned: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", self.name):
            raise ValueError(f"a study name is letters, digits, '.', '_' or '-', got {self.name!r}")
        if not self.presets:
            raise ValueError("a study needs at least one preset")
        for preset in self.presets:
            if preset not in PRESETS:
                raise ValueError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
        for preset, pins in self.pinned.items():
            if preset not in self.presets:
                raise ValueError(
                    f"[pinned.{preset}] pins a preset the study does not run; presets: {', '.join(self.presets)}"
                )
            if not isinstance(pins, Mapping):
                raise ValueError(f"[pinned.{preset}] must be a table of knob = value, e.g. [pinned.{preset}] t = 200")
        for knob, values in self.grid.items():
            if knob not in FIELDS and "." not in knob:
                raise ValueError(f"unknown knob {knob!r} in the grid; knobs: {', '.join(sorted(FIELDS))}")
            if knob == "seed":
                raise ValueError("vary the phase-1 seed with 'seeds', not in the grid")
            if not values:
                raise ValueError(f"the grid gives {knob!r} no values; give at least one")
        if not self.conditions:
            raise ValueError("conditions, when given, need at least one entry")
        n_cells = self.n_cells
        if n_cells > MAX_CELLS:
            raise ValueError(
                f"the study has {n_cells} cells (presets x conditions x grid points x seeds); "
                f"a study takes at most {MAX_CELLS}: give fewer values or seeds"
            )

    @property
    def n_cells(self) -> int:
        """How many cells the spec makes (counted, not built)."""
        return (
            len(self.presets) * len(self.conditions) * math.prod(len(v) for v in self.grid.values()) * len(self.seeds)
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], name: str = "study") -> StudySpec:
        """A spec from parsed TOML (or the same built inline); a field of the wrong type is named with its type."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a study spec is a table of keys (name, presets, seeds, grid, ...), got {_kind(data)}")
        known = {"name", "presets", "preset", "seeds", "grid", "conditions", "fixed", "pinned"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown study key(s) {unknown}; keys: {', '.join(sorted(known))}")
        key = "presets" if "presets" in data else "preset"
        presets = data.get(key, "paper")
        if isinstance(presets, str):
            presets = [presets]
        if not isinstance(presets, (list, tuple)) or not all(isinstance(p, str) for p in presets):
            raise ValueError(
                f'study field {key!r} must be a preset name or a list of them, e.g. ["paper"], got {presets!r}'
            )
        grid_raw = _table(data, "grid", "a table of knob = [values], e.g. [grid] t = [10, 25]")
        grid = {k: tuple(v) if isinstance(v, (list, tuple)) else (v,) for k, v in grid_raw.items()}
        conditions_raw = _table(data, "conditions", "tables of overrides, e.g. [conditions.blue] color = 'blue'")
        if not all(isinstance(v, Mapping) for v in conditions_raw.values()):
            raise ValueError(
                "study field 'conditions' must be tables of overrides, e.g. [conditions.blue] color = 'blue'"
            )
        conditions = {k: dict(v) for k, v in conditions_raw.items()} if "conditions" in data else {"default": {}}
        study_name = data.get("name", name)
        if not isinstance(study_name, str):
            raise ValueError(f"study field 'name' must be a string, got {study_name!r}")
        try:
            seeds = parse_seeds(data.get("seeds", 0))
        except ValueError as err:
            raise ValueError(f"study field 'seeds': {err}") from err
        return cls(
            name=study_name,
            presets=tuple(presets),
            seeds=seeds,
            grid=grid,
            conditions=conditions,
            fixed=dict(_table(data, "fixed", "a table of knob = value, e.g. [fixed] split = 'test'")),
            pinned={
                k: dict(v) if isinstance(v, Mapping) else v
                for k, v in _table(
                    data, "pinned", "tables of one preset's overrides, e.g. [pinned.imitate] t = 200"
                ).items()
            },
        )

    @classmethod
    def from_file(cls, path: str | Path) -> StudySpec:
        """Read a TOML study file."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"study file not found: {p} (a TOML file; see studies/ for examples)")
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{p} is not a valid TOML study file ({err})") from err
        except RecursionError as err:
            raise ValueError(f"{p} is not a valid TOML study file (nested too deeply to read)") from err
        spec = cls.from_mapping(data, name=p.stem)
        if not set(data) & {"presets", "preset", "grid", "conditions", "seeds"}:
            raise ValueError(
                f"{p} {'is empty' if not data else 'says nothing to run'}: a study file needs presets = [...] "
                '(the presets it runs, e.g. presets = ["paper"]) and what it varies: seeds, [grid] or '
                "[conditions]; see studies/ for examples"
            )
        return spec

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON-ready data (written beside the study's results)."""
        return {
            "name": self.name,
            "presets": list(self.presets),
            "seeds": list(self.seeds),
            "grid": {k: list(v) for k, v in self.grid.items()},
            "conditions": {
                k: {kk: list(vv) if isinstance(vv, tuple) else vv for kk, vv in v.items()}
                for k, v in self.conditions.items()
            },
            "fixed": {k: list(v) if isinstance(v, tuple) else v for k, v in self.fixed.items()},
            **(
                {
                    "pinned": {
                        p: {k: list(v) if isinstance(v, tuple) else v for k, v in pins.items()}
                        for p, pins in self.pinned.items()
                    }
                }
                if self.pinned
                else {}
            ),
        }

    def _check_overrides(self) -> None:
        """Check ``[fixed]`` and each ``[pinned.PRESET]`` on their own: a value the grid or a condition
        overrides in every cell is checked too (``t = "two hundred"`` under a grid of ``t``)."""
        for preset in self.presets:
            for where, overrides in (("[fixed]", self.fixed), (f"[pinned.{preset}]", self.pinned.get(preset, {}))):
                for knob, value in overrides.items():
                    try:
                        ExperimentConfig.from_preset(preset).override(
                            {knob: tuple(value) if isinstance(value, list) else value}
                        )
                    except ValueError as err:
                        raise ValueError(f"study {where} (preset {preset}): {err}") from err

    def cells(self) -> list[Cell]:
        """Every cell, validated (and ``[fixed]`` and ``[pinned]`` on their own); an error names the first
        cell the config rejects."""
        knobs = list(self.grid)
        cells: list[Cell] = []
        for preset, (cname, condition), values, seed in itertools.product(
            self.presets, self.conditions.items(), itertools.product(*self.grid.values()), self.seeds
        ):
            point = tuple(zip(knobs, values, strict=True))
            overrides = {**self.fixed, **self.pinned.get(preset, {}), **dict(point), **condition, "seed": seed}
            overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
            try:
                config = ExperimentConfig.from_preset(preset).override(overrides)
            except ValueError as err:
                where = ", ".join(f"{k}={v}" for k, v in point) or "no grid"
                raise ValueError(
                    f"study cell (preset {preset}, condition {cname}, {where}, seed {seed}): {err}"
                ) from err
            cells.append(Cell(preset, cname, point, seed, config))
        self._check_overrides()  # what the grid or a condition overrode in every cell
        return cells


def inline_spec(
    grid: Sequence[str], seeds: str, presets: Sequence[str], fixed: Sequence[str], conditions: Sequence[str], name: str
) -> StudySpec:
    """A spec from command-line options: ``--grid knob=v1,v2``, ``--set knob=v``, ``--condition name:knob=v,...``."""
    grid_values: dict[str, tuple[Any, ...]] = {}
    for item in grid:
        knob, text = parse_assignment(item)
        grid_values[knob] = tuple(parse_value(v) for v in text.split(",") if v.strip())
    fixed_values = {k: parse_value(v) for k, v in (parse_assignment(item) for item in fixed)}
    named: dict[str, dict[str, Any]] = {}
    for item in conditions:
        cname, sep, rest = item.partition(":")
        if not sep or not cname:
            raise ValueError(f"expected --condition NAME:knob=value[;knob=value], got {item!r}")
        named[cname] = {k: parse_value(v) for k, v in (parse_assignment(p) for p in rest.split(";") if p.strip())}
    data: dict[str, Any] = {"name": name, "presets": list(presets or ["paper"]), "seeds": seeds, "grid": grid_values}
    if fixed_values:
        data["fixed"] = fixed_values
    if named:
        data["conditions"] = named
    return StudySpec.from_mapping(data)
