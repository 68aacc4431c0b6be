"""The commands the dashboard's page may send to drive the twin, read and checked before they reach the run.

A command is a small JSON object with a ``cmd``:

- ``{"cmd": "joints", "degrees": {"r_elbow": 60, ...}}``: set some joints (the others keep
  the twin's posture); a value outside the paper's range is clamped, and the answer names it;
- ``{"cmd": "showcase", "index": i}``: one of the showcase postures (Fig. 2 of the paper);
- ``{"cmd": "random"}``: a posture drawn uniformly in the paper's ranges (the wrists stay at 0);
- ``{"cmd": "scene", "color": ..., "background": ..., "camera_offset": [x, y, z], "body": ...}``:
  the twin's look (any of the four; an offset beyond :data:`MAX_OFFSET_M` is clamped; ``body``
  is the twin's body backend, e.g. ``mujoco-humanoid``: the learner keeps its own);
- ``{"cmd": "release"}``: the twin goes back to the test postures.

:func:`parse_command` turns the request body into a :class:`Command` or raises
:class:`CommandError` with the HTTP status and one line.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, PAPER_RANGES_DEG, as_posture

MAX_BODY_BYTES = 4096
"""The largest command body accepted."""
MAX_OFFSET_M = 0.2
"""The largest camera offset per coordinate (metres) the page may set."""
COMMANDS = ("joints", "showcase", "random", "scene", "release")


class CommandError(ValueError):
    """A command the server refuses: the HTTP ``status`` and a one-line message."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Command:
    """A checked command: its ``kind``, the twin's ``posture`` (degrees) for posture commands, the joints whose
    values were ``clamped``, and for ``scene`` the ``scene`` changes (phase-2 config fields)."""

    kind: str
    posture: np.ndarray | None = None
    clamped: tuple[str, ...] = ()
    scene: dict[str, Any] = field(default_factory=dict)

    def answer(self) -> dict[str, Any]:
        """What the page is told: JSON-ready."""
        out: dict[str, Any] = {"ok": True, "cmd": self.kind, "clamped": list(self.clamped)}
        if self.posture is not None:
            out["degrees"] = {name: round(float(a), 3) for name, a in zip(JOINT_NAMES, self.posture, strict=True)}
        if self.scene:
            out["scene"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.scene.items()}
        return out


def _number(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CommandError(400, f"{what} must be a finite number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer of 400 digits (math.isfinite raises on it too)
        raise CommandError(400, f"{what} must be a finite number, got an integer too large for one") from None
    if not math.isfinite(number):
        raise CommandError(400, f"{what} must be a finite number, got {value!r}")
    return number


def _object(body: bytes) -> dict[str, Any]:
    if len(body) > MAX_BODY_BYTES:
        raise CommandError(413, f"a command is at most {MAX_BODY_BYTES} bytes, got {len(body)}")
    try:
        data = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise CommandError(400, 'a command is a JSON object such as {"cmd": "random"}') from None
    if not isinstance(data, dict) or not isinstance(data.get("cmd"), str):
        raise CommandError(400, 'a command is a JSON object with a "cmd" string, such as {"cmd": "random"}')
    if data["cmd"] not in COMMANDS:
        raise CommandError(400, f"unknown command {data['cmd'][:40]!r}; commands: {', '.join(COMMANDS)}")
    return data


def _joints(data: dict[str, Any], base: np.ndarray) -> Command:
    degrees = data.get("degrees")
    if not isinstance(degrees, dict) or not degrees:
        raise CommandError(400, 'joints needs "degrees": an object of joint name -> degrees, such as {"r_elbow": 60}')
    unknown = sorted(str(k)[:40] for k in degrees if k not in JOINT_NAMES)
    if unknown:
        raise CommandError(400, f"unknown joint {unknown[0]!r}; joints: {', '.join(JOINT_NAMES)}")
    posture = np.array(base, dtype=np.float64)
    clamped = []
    for name, value in degrees.items():
        i = JOINT_NAMES.index(name)
        wanted = _number(value, f"joint {name}")
        lo, hi = PAPER_RANGES_DEG[i]
        posture[i] = min(max(wanted, lo), hi)
        if posture[i] != wanted:
            clamped.append(name)
    return Command("joints", as_posture(posture), tuple(clamped))


def random_posture(rng: np.random.Generator) -> np.ndarray:
    """A posture drawn uniformly in the paper's ranges of the moving joints; the wrists at 0."""
    posture = np.zeros(len(JOINT_NAMES))
    lo, hi = PAPER_RANGES_DEG[MOVING_DOF, 0], PAPER_RANGES_DEG[MOVING_DOF, 1]
    posture[MOVING_DOF] = rng.uniform(lo, hi)
    return as_posture(posture)


def _scene(data: dict[str, Any]) -> Command:
    changes: dict[str, Any] = {}
    clamped = []
    for key in ("color", "background"):
        if key in data:
            if not isinstance(data[key], str) or not data[key].strip() or len(data[key]) > 200:
                raise CommandError(400, f"scene {key} must be a colour name, '#rrggbb' or 'r,g,b' (or a photo)")
            changes[f"phase2.{key}"] = data[key].strip()
    if "camera_offset" in data:
        offset = data["camera_offset"]
        if not isinstance(offset, list) or len(offset) != 3:
            raise CommandError(400, f"scene camera_offset must be 3 numbers [x, y, z] in metres, got {offset!r}"[:200])
        values = [_number(v, "scene camera_offset") for v in offset]
        kept = [min(max(v, -MAX_OFFSET_M), MAX_OFFSET_M) for v in values]
        clamped += [axis for axis, v, k in zip("xyz", values, kept, strict=True) if v != k]
        changes["phase2.camera_offset"] = tuple(kept)
    if "body" in data:
        if not isinstance(data["body"], str) or not data["body"].strip() or len(data["body"]) > 100:
            raise CommandError(400, "scene body must be the name of a body backend, e.g. mujoco-humanoid")
        changes["body.twin"] = data["body"].strip()
    if not changes:
        raise CommandError(400, "scene needs at least one of color, background, camera_offset, body")
    return Command("scene", clamped=tuple(f"camera_offset.{a}" for a in clamped), scene=changes)


def parse_command(body: bytes, *, base: np.ndarray, showcase: np.ndarray, rng: np.random.Generator) -> Command:
    """The command in a request ``body``; posture commands start from ``base`` (the twin's posture now).

    Raises:
        CommandError: malformed (400), unknown (400) or too large (413), with one line.
    """
    data = _object(body)
    kind = data["cmd"]
    if kind == "joints":
        return _joints(data, base)
    if kind == "showcase":
        index = data.get("index")
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(showcase):
            raise CommandError(400, f'showcase needs "index": a whole number in 0..{len(showcase) - 1}')
        return Command("showcase", as_posture(showcase[index]))
    if kind == "random":
        return Command("random", random_posture(rng))
    if kind == "scene":
        return _scene(data)
    return Command("release")
