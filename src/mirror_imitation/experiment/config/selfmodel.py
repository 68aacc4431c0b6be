"""The self-model's config section: its self-images (how many, babbled how, at what resolution) and its network.

Every field joined after configs were first hashed (``later``), so a config
without a self-model keeps its hash; :data:`~mirror_imitation.experiment.config.sections.SECTIONS`
names it ``selfmodel``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mirror_imitation.knobs import knob
from mirror_imitation.perception.selfnet import NetSettings

MAX_SELF_FRAMES = 50_000
"""The most self-images a self-model may be trained on (more would not fit a machine's memory at R = 64)."""
SELF_MS_PER_FRAME = 45.0
"""About what rendering and focusing one self-image costs (ms, 224 px, one core): for the cost a refusal names."""
ANSWERS = ("memory", "direct")
"""How phase 2 answers with a self-model: through the memory of its keys, or with its own predicted joints."""


def _frames_cost(n: int, resolution: int) -> str:
    """What ``n`` self-images cost: the hours of rendering and the gigabytes of images."""
    hours = n * SELF_MS_PER_FRAME / 3.6e6
    gigabytes = n * 2 * resolution * resolution * 4 / 1e9
    return f"about {hours:.1f} hours of rendering and {gigabytes:.1f} GB of images at resolution {resolution}"


@dataclass(frozen=True)
class SelfModelConfig(NetSettings):
    """The self-model (a key the robot learns, ``--encoder selfmodel:embed|joints``): its self-images and network.

    Before phase 1 the learner babbles ``frames`` frames at the mirror (goals
    ``goals``, steps ``step_deg`` and seed ``seed``; unset: phase 1's), keeps
    each arm's focused image half at ``resolution`` x ``resolution`` with the
    joints it felt, and trains one small network per arm on them (the fields
    of :class:`~mirror_imitation.perception.selfnet.NetSettings`). ``answer``
    says how phase 2 answers: through the memory of the network's keys, or
    with the network's own joints. Every field joined after configs were first
    hashed, so a config without a self-model keeps its hash.
    """

    frames: int = field(
        default=4000,
        metadata=knob(
            "--self-frames",
            name="self_frames",
            help="self-model: self-images babbled before phase 1 (N, above t)",
            minimum=1,
            later=True,
        ),
    )
    resolution: int = field(
        default=64,
        metadata=knob(
            "--self-res",
            name="self_res",
            help="self-model: side of each arm's image half (R x R)",
            minimum=4,
            maximum=256,
            later=True,
        ),
    )
    goals: str | None = field(
        default=None,
        metadata=knob(
            "--self-goals",
            name="self_goals",
            help="self-model: where its babbling goes: latent, postures or cover",
            unset="phase 1's --goals",
            metavar="KIND",
            later=True,
        ),
    )
    step_deg: float | None = field(
        default=None,
        metadata=knob(
            "--self-step-deg",
            name="self_step_deg",
            help="self-model: joint step per self-image",
            unset="phase 1's --step-deg",
            positive=True,
            later=True,
        ),
    )
    seed: int | None = field(
        default=None,
        metadata=knob(
            "--self-seed",
            name="self_seed",
            help="self-model: babbling seed of its self-images",
            unset="phase 1's --seed",
            minimum=0,
            later=True,
        ),
    )
    answer: str = field(
        default="memory",
        metadata=knob(
            "--answer",
            help="with a self-model, phase 2 answers through the memory of its keys or with its own predicted joints",
            choices=ANSWERS,
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frames > MAX_SELF_FRAMES:
            raise ValueError(
                f"selfmodel.frames (--self-frames) of {self.frames} self-images would cost "
                f"{_frames_cost(self.frames, self.resolution)}; give at most {MAX_SELF_FRAMES}"
            )
        if self.goals is not None:
            from mirror_imitation.experiment.goals import GOAL_KINDS

            if self.goals not in GOAL_KINDS:
                raise ValueError(
                    f"selfmodel.goals (--self-goals) must be one of {', '.join(GOAL_KINDS)}, got {self.goals!r}"
                )
        if self.step_deg is not None:
            from mirror_imitation.sim.motion import check_step

            object.__setattr__(self, "step_deg", check_step(self.step_deg))
        self.check_resolution(self.resolution)
