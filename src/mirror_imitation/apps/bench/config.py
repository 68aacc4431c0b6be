"""What ``mirror-imitation bench`` measures: :class:`BenchConfig`, each field with its knob (the options come from them).

By default every installed body backend (:func:`installed_bodies`) and every
encoder (:func:`default_encoders`) is measured; list options are
comma-separated (:func:`parse_list`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from mirror_imitation.core.rules import RULES
from mirror_imitation.experiment.workercount import check_workers
from mirror_imitation.knobs import check_knobs, knob
from mirror_imitation.perception import ENCODERS, check_encoder_spec
from mirror_imitation.perception.focus import parse_focus
from mirror_imitation.sim import BODIES, make_body
from mirror_imitation.sim.scene import check_scene_spec


def installed_bodies() -> tuple[str, ...]:
    """The body backends that can be built here (an optional one whose extra is missing is left out)."""
    found = []
    for name in BODIES:
        try:
            make_body(name).close()
        except (ModuleNotFoundError, ImportError, RuntimeError, OSError):
            continue
        found.append(name)
    return tuple(found)


def default_encoders() -> tuple[str, ...]:
    """Every registered encoder that takes no argument, and every encoder spec a preset names."""
    from mirror_imitation.experiment.config import PRESETS

    names = {name for name in ENCODERS if not ENCODERS.get(name).accepts.needs_arg}
    names |= {str(p["encoder"]) for p in PRESETS.values() if "encoder" in p}
    return tuple(sorted(names))


def parse_list(text: str, cast: Callable[[str], Any] = str) -> tuple[Any, ...]:
    """``"a,b"`` -> ``("a", "b")`` (each item through ``cast``)."""
    items = tuple(cast(p.strip()) for p in text.split(",") if p.strip())
    if not items:
        raise ValueError(f"expected a comma-separated list, got {text!r}")
    return items


def parse_ints(text: str) -> tuple[int, ...]:
    """``"1,8"`` -> ``(1, 8)``."""
    return parse_list(text, int)


def check_run_preset(value: object) -> str | None:
    """The preset of the measured whole run: a preset's name, or None (``none``: no run)."""
    from mirror_imitation.experiment.config import PRESETS

    if value is None or value == "none":
        return None
    if not isinstance(value, str) or value not in PRESETS:
        raise ValueError(f"--run-preset {value!r} is no preset; choose one of {', '.join(PRESETS)} or none")
    return value


MAX_IMAGES = 1000
"""The most images (and postures) a stage measurement takes: 8 by default; 1000 of 224 x 224 pixels are
150 MB, and 10^12 asked for a 73 TiB allocation."""
MAX_FRAMES = 5000
"""The most phase-1 frames (and phase-2 postures) a measurement takes: as many as a run's ``--max-frames``."""


def _positive(help: str, flag: str | None = None, maximum: int | None = None) -> dict[str, Any]:
    return knob(flag, help=help, minimum=1, maximum=maximum)


@dataclass(frozen=True)
class BenchConfig:
    """What ``bench`` measures: the options to compare and how long to measure each (each knob gives
    ``bench`` an option).

    ``bodies`` and ``encoders`` empty mean every installed one (see the module doc);
    ``run_preset`` ``None`` leaves the whole run out; ``run_overrides`` are flat
    config overrides of that run (``run_n_test`` sets its ``n_test``).
    """

    bodies: tuple[str, ...] = field(
        default=(),
        metadata=knob("--bodies", help="body backends, comma-separated", parse=parse_list, unset="every installed one"),
    )
    encoders: tuple[str, ...] = field(
        default=(),
        metadata=knob(
            "--encoders",
            help="encoders, comma-separated",
            parse=parse_list,
            unset="every registered one without an argument, and the presets'",
        ),
    )
    batch_sizes: tuple[int, ...] = field(
        default=(1, 8), metadata=knob("--batch-sizes", help="encoder batch sizes, comma-separated", parse=parse_ints)
    )
    workers: tuple[int, ...] = field(
        default=(0, 1),
        metadata=knob("--workers", help="render worker counts of phases 1 and 2, comma-separated", parse=parse_ints),
    )
    pooling: str = field(default="cls", metadata=knob("--pooling", help="ViT pooling of the encoders"))
    images: int = field(
        default=8, metadata=_positive("images (and postures) per stage measurement", "--images", MAX_IMAGES)
    )
    frames: int = field(default=48, metadata=_positive("phase-1 frames per measurement", "--frames", MAX_FRAMES))
    twin_postures: int = field(
        default=24, metadata=_positive("phase-2 postures per measurement", "--twin-postures", MAX_FRAMES)
    )
    repeats: int = field(default=3, metadata=_positive("interleaved rounds; the median is kept", "--repeats"))
    rules: tuple[str, ...] = field(
        default=("dot", "cosine"),
        metadata=knob("--rules", help="association rules to time a query of", parse=parse_list),
    )
    t: int = field(default=100, metadata=_positive("pairs in the memory when a query is timed", "--t"))
    gemm_size: int = field(default=768, metadata=_positive("the side of the matrices of the compute limit"))
    run_preset: str | None = field(
        default="paper",
        metadata=knob(
            "--run-preset", help="the preset of the whole run measured (none: no run)", check=check_run_preset
        ),
    )
    run_overrides: dict[str, Any] = field(default_factory=dict)
    run_n_test: int | None = field(
        default=None,
        metadata=knob("--run-n-test", help="held-out postures of that run", unset="the preset's", minimum=1),
    )
    run_workers: int = field(default=1, metadata=knob("--run-workers", help="render workers of that run", minimum=0))
    foci: tuple[str, ...] = field(
        default=("none", "motion", "align", "saliency"),
        metadata=knob("--foci", help="foci to time, space-separated", nargs="+"),
    )
    focus_iou: tuple[str, ...] = field(
        default=(),
        metadata=knob(
            "--focus-iou",
            help="also measure each focus's mask IoU against the renderer's mask on the twin before these scenes",
            nargs="+",
            metavar="SCENE",
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "bench")
        if not self.batch_sizes or not self.workers:
            raise ValueError("bench needs at least one batch size and worker count")
        if any(b < 1 for b in self.batch_sizes) or any(w < 0 for w in self.workers):
            raise ValueError("batch sizes must be >= 1 and worker counts >= 0")
        for w in self.workers:
            check_workers(w, "bench --workers")
        check_workers(self.run_workers, "bench --run-workers")
        for body in self.bodies:
            BODIES.get(body)  # an unknown body is refused here, before the bench measures anything
        for rule in self.rules:
            RULES.get(rule)  # likewise a rule, an encoder or a pooling: the stages before theirs take minutes
        for spec in self.encoders or default_encoders():
            check_encoder_spec(spec, self.pooling)
        for focus in self.foci:
            parse_focus(focus)
        for scene in self.focus_iou:
            check_scene_spec(scene, "a focus IoU scene")

    def run_settings(self) -> dict[str, Any]:
        """The flat overrides of the measured whole run: ``run_overrides``, and ``n_test`` if ``run_n_test`` is set."""
        extra = {} if self.run_n_test is None else {"n_test": self.run_n_test}
        return {**self.run_overrides, **extra}

    def resolved(self) -> BenchConfig:
        """This config with empty ``bodies`` / ``encoders`` replaced by every installed one."""
        return replace(self, bodies=self.bodies or installed_bodies(), encoders=self.encoders or default_encoders())
