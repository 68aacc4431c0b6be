"""The experiment's configuration: a frozen dataclass that validates itself, and the presets.

``ExperimentConfig`` holds every knob of a run; it is written as
``config.json`` beside every result and can be read back to repeat the run
bit for bit. Presets name tested settings: ``paper`` is the paper's (t=100,
d=sqrt(384), eps=0.2, dot-product rule, the default encoder); ``best`` is the
best setting found on the validation postures (see README).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import __version__
from .body import N_DOF, as_postures

if TYPE_CHECKING:
    from .babbling import BabblingConfig

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"t": 100, "d": "sqrt", "eps": 0.2, "rule": "dot", "encoder": "dinov2-vits14", "pooling": "cls"},
    "best": {"t": 100, "d": 0.02, "eps": 0.12, "rule": "cosine", "encoder": "pixels:32", "pooling": "cls", "path": "latent"},
    "best-vit": {"t": 100, "d": 0.05, "eps": 0.2, "rule": "cosine", "encoder": "dinov2-vits14", "pooling": "grid:4"},
}
"""Named settings; explicit options override them."""

SPLITS = ("test", "validation")
PATHS = ("joint", "latent")


def parse_d(value: str | float) -> float | str:
    """``d`` from the command line: ``sqrt``, ``1/n`` or a positive number."""
    if isinstance(value, str) and value in ("sqrt", "1/n"):
        return value
    try:
        number = float(value)
    except ValueError as err:
        raise ValueError(f"d must be 'sqrt', '1/n' or a positive number, got {value!r}") from err
    if not np.isfinite(number) or number <= 0:
        raise ValueError(f"d must be a positive number (or 'sqrt', '1/n'), got {value!r}")
    return number


def load_postures_file(path: str | Path) -> np.ndarray:
    """Read a JSON list of postures (each 10 angles in degrees, paper joint order); validated, not clamped."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"postures file not found: {p} (a JSON list of {N_DOF}-angle lists in degrees)")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{p} is not valid JSON ({err}); it must be a list of {N_DOF}-angle lists in degrees") from err
    if not isinstance(data, list) or not data or not all(isinstance(row, list) for row in data):
        raise ValueError(f"{p} must hold a non-empty JSON list of postures, each a list of {N_DOF} angles in degrees")
    for i, row in enumerate(data):
        if len(row) != N_DOF:
            raise ValueError(f"{p}: posture {i} has {len(row)} angles; every posture needs {N_DOF} (right arm then left arm, degrees)")
    return as_postures(data, clamp=False)


@dataclass(frozen=True)
class ExperimentConfig:
    """Every knob of one run of the experiment.

    Memory: ``t`` pairs at most, association ``rule`` with scale ``d``,
    phase-1 accuracy ``eps``. Perception: ``encoder`` and ``pooling``.
    Phase 1: babbling ``seed``, joint step per frame ``step_deg``, movement
    ``path`` (straight in joint space, or in latent space), the range
    ``latent_range`` r of the random latent goals in [-r, r]^2, a safety
    cap ``max_frames``, ``mirror`` (see the flipped view, as in a real
    mirror), ``present_test`` (show the showcase postures first).
    Phase 2: the twin's ``color``, ``background`` and ``camera_offset``; the
    held-out postures (``n_test`` of the babbling test split, drawn with
    ``test_seed`` from ``split``), or the user's ``postures_file``.
    Postures come from the babbling dataset of ``dataset_n`` postures
    (``dataset_seed``), whose last sixth is its test split.
    """

    preset: str = "paper"
    seed: int = 0
    t: int = 100
    d: float | str = "sqrt"
    eps: float = 0.2
    rule: str = "dot"
    encoder: str = "dinov2-vits14"
    pooling: str = "cls"
    step_deg: float = 3.0
    path: str = "joint"
    latent_range: float = 1.0
    max_frames: int = 5000
    mirror: bool = True
    present_test: bool = False
    color: str = "red"
    background: str = "white"
    camera_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    test_seed: int = 0
    n_test: int = 100
    split: str = "test"
    postures_file: str | None = None
    vae_dir: str | None = None
    dataset_seed: int = 0
    dataset_n: int = 60_000

    def __post_init__(self) -> None:
        from .memory import RULES, resolve_scale
        from .perception import available_encoders
        from .robot import parse_color
        from .vit_onnx import check_pooling

        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; presets: {', '.join(PRESETS)}")
        for name in ("seed", "test_seed", "dataset_seed"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"{name} must be an integer, got {getattr(self, name)!r}")
        if not isinstance(self.t, int) or self.t < 1:
            raise ValueError(f"t (the number of pairs to collect) must be an integer >= 1, got {self.t!r}")
        if isinstance(self.d, str) and self.d not in ("sqrt", "1/n"):
            object.__setattr__(self, "d", parse_d(self.d))
        resolve_scale(self.d, 1)
        if not np.isfinite(self.eps) or self.eps < 0:
            raise ValueError(f"eps must be a number >= 0, got {self.eps!r}")
        if self.rule not in RULES:
            raise ValueError(f"unknown association rule {self.rule!r}; rules: {', '.join(RULES)}")
        name, _, arg = self.encoder.partition(":")
        if name not in available_encoders():
            raise ValueError(f"unknown encoder {self.encoder!r}; encoders: {', '.join(available_encoders())} (onnx:PATH for a file)")
        if name == "onnx" and not Path(arg).is_file():
            raise FileNotFoundError(f"encoder file not found: {arg!r} (give onnx:PATH to an existing ONNX image backbone)")
        if name in ("dinov2-vits14", "random-vit", "onnx"):
            check_pooling(self.pooling)
        elif self.pooling != "cls":
            raise ValueError(f"encoder {name!r} has no token pooling; leave pooling at 'cls'")
        if self.path not in PATHS:
            raise ValueError(f"path must be one of {', '.join(PATHS)} (how babbling moves between goals), got {self.path!r}")
        if not (np.isfinite(self.latent_range) and self.latent_range > 0):
            raise ValueError(f"latent_range must be > 0 (babbling draws latent goals in [-r, r]^2), got {self.latent_range!r}")
        if not self.step_deg > 0:
            raise ValueError(f"step_deg must be > 0, got {self.step_deg}")
        if not isinstance(self.max_frames, int) or self.max_frames < self.t:
            raise ValueError(f"max_frames must be an integer >= t ({self.t}), got {self.max_frames!r}")
        parse_color(self.color)
        parse_color(self.background)
        offset = tuple(float(v) for v in self.camera_offset)
        if len(offset) != 3 or not np.isfinite(offset).all():
            raise ValueError(f"camera_offset must be 3 numbers x,y,z in metres, got {self.camera_offset!r}")
        object.__setattr__(self, "camera_offset", offset)
        if not isinstance(self.dataset_n, int) or self.dataset_n < 24 or self.dataset_n % 4:
            raise ValueError(f"dataset_n must be a multiple of 4 and >= 24, got {self.dataset_n!r}")
        if not isinstance(self.n_test, int) or self.n_test < 1:
            raise ValueError(f"n_test must be an integer >= 1, got {self.n_test!r}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {self.split!r}")
        if self.postures_file is not None:
            load_postures_file(self.postures_file)
        if self.vae_dir is not None and not Path(self.vae_dir).is_dir():
            raise FileNotFoundError(f"VAE folder not found: {self.vae_dir} (make one with mirror-imitation train-vae --out DIR)")

    @classmethod
    def from_preset(cls, preset: str = "paper", **overrides: Any) -> "ExperimentConfig":
        """The preset's settings with ``overrides`` (those not None) applied on top."""
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}; fields: {', '.join(sorted(known))}")
        values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
        return cls(preset=preset, **values)

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON-ready data (with the package version, for the record)."""
        return {**asdict(self), "camera_offset": list(self.camera_offset), "package_version": __version__}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ExperimentConfig":
        """Rebuild a config from :meth:`to_dict` output (``package_version`` is ignored)."""
        values = {k: v for k, v in data.items() if k != "package_version"}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown} in saved config; fields: {', '.join(sorted(known))}")
        if "camera_offset" in values:
            values["camera_offset"] = tuple(values["camera_offset"])
        return cls(**values)

    def dataset_config(self) -> "BabblingConfig":
        """The babbling dataset the held-out postures come from."""
        from .babbling import BabblingConfig

        return BabblingConfig(n=self.dataset_n, n_test=self.dataset_n // 6, seed=self.dataset_seed)

    def with_(self, **changes: Any) -> "ExperimentConfig":
        """A copy with ``changes`` applied (validated again)."""
        return replace(self, **changes)


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``mirror-imitation run``."""
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="base setting (default: paper)")
    p.add_argument("--out", default=None, help="results folder (default: a new one under runs/); never overwritten")
    p.add_argument("--seed", type=int, default=None, help="babbling seed of phase 1 (default 0)")
    p.add_argument("--t", type=int, default=None, help="number of pairs to collect")
    p.add_argument("--d", default=None, help="scale of the association: sqrt, 1/n or a number")
    p.add_argument("--eps", type=float, default=None, help="phase-1 accuracy in latent units")
    p.add_argument("--encoder", default=None, help="image encoder: dinov2-vits14, pixels[:S], random-vit, onnx:PATH")
    p.add_argument("--pooling", default=None, help="ViT pooling: cls, mean, grid:G, cls+mean")
    p.add_argument("--rule", default=None, help="association rule: dot (paper), cosine, rbf, zcosine")
    p.add_argument("--postures", default=None, dest="postures_file", help="JSON list of 10-angle postures for the twin")
    p.add_argument("--test-seed", type=int, default=None, help="seed that draws the held-out postures (default 0)")
    p.add_argument("--n-test", type=int, default=None, help="number of held-out postures (default 100)")
    p.add_argument("--split", default=None, choices=SPLITS, help="draw held-out postures from test (default) or validation")
    p.add_argument("--color", default=None, help="the twin's cover colour: red, blue, ..., '#rrggbb'")
    p.add_argument("--background", default=None, help="the twin's background colour")
    p.add_argument("--camera-offset", default=None, help="shift of the view of the twin, x,y,z metres")
    p.add_argument("--present-test", action="store_true", default=None, help="present the showcase postures in phase 1 first")
    p.add_argument("--step-deg", type=float, default=None, help="joint step per frame while babbling (default 3)")
    p.add_argument("--path", default=None, choices=PATHS, help="babbling moves in a straight line in joint space (default) or latent space")
    p.add_argument("--latent-range", type=float, default=None, help="babbling goals G(z) with z uniform in [-r, r]^2 (default 1, the paper's)")
    p.add_argument("--max-frames", type=int, default=None, help="safety cap on phase-1 frames (default 5000)")
    p.add_argument("--no-mirror", action="store_false", default=None, dest="mirror", help="phase 1 sees an unflipped front view")
    p.add_argument("--vae", default=None, dest="vae_dir", help="VAE folder (default: the packaged VAE)")
    p.add_argument("--config", default=None, dest="config_file", help="repeat the run of a saved config.json")
    p.add_argument("--resume", default=None, help="finish an interrupted run in this folder from its config.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def config_from_args(args: argparse.Namespace) -> ExperimentConfig:
    """The resolved config of ``mirror-imitation run`` options (a saved config, then preset, then options)."""
    overrides = {
        f.name: getattr(args, f.name)
        for f in fields(ExperimentConfig)
        if f.name != "preset" and getattr(args, f.name, None) is not None
    }
    if "d" in overrides:
        overrides["d"] = parse_d(overrides["d"])
    if "camera_offset" in overrides:
        parts = str(overrides["camera_offset"]).split(",")
        try:
            overrides["camera_offset"] = tuple(float(v) for v in parts)
        except ValueError as err:
            raise ValueError(f"--camera-offset must be x,y,z in metres, got {overrides['camera_offset']!r}") from err
    if getattr(args, "config_file", None):
        from .fileio import read_json

        base = ExperimentConfig.from_dict(read_json(args.config_file))
        return base.with_(**overrides)
    return ExperimentConfig.from_preset(args.preset, **overrides)
