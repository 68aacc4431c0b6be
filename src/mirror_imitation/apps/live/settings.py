"""The live mode's own settings, each field with its knob (``mirror-imitation live``'s options come from them).

:class:`LiveConfig` holds what the batch run does not have (the joint
speed, the clock, the duration, the hold of each twin posture, the game,
the simulated cost of each agent, a saved memory to start phase 2 from);
:class:`ServeOptions` where the dashboard listens. Both check their values
with :func:`~mirror_imitation.knobs.check_knobs` (LiveConfig) when built.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from mirror_imitation.apps.live.clock import CLOCKS
from mirror_imitation.knobs import check_knobs, knob

if TYPE_CHECKING:
    from mirror_imitation.apps.live.clock import BatchCost
    from mirror_imitation.perception import ImageEncoder

MIN_JOINT_SPEED = 0.1
"""The slowest joint speed a live run may ask for (deg/s): a slower one never gets anywhere."""
MAX_JOINT_SPEED = 1000.0
"""The fastest joint speed (deg/s): faster than any servo; beyond it a movement is one jump."""
MAX_HOLD_S = 60.0
"""The longest hold of a twin posture (s); a longer one only delays the run (a sim-clock run never ends)."""
MAX_FRAME_STEP_DEG = 180.0
"""The widest joint range (deg): a larger frame step would offer phase 1 one frame and never fill the memory."""
MAX_STILL_THRESHOLD = 255.0
"""The largest mean difference of two 8-bit frames."""
MAX_PERCEPTION_BATCH = 64
"""The most mirror frames perception may encode in one call (each waits in memory until then)."""


@dataclass(frozen=True)
class LiveConfig:
    """The live run's own knobs; each field's knob says what it does (and gives ``live`` its option).

    ``game``: phase 1 is the imitation game with the person of the source (a
    pair when the mean absolute frame difference stayed below
    ``still_threshold`` for ``still_frames`` frames). ``render_process``: with
    the wall clock, the cameras render in child processes, because PyBullet
    holds the GIL while it renders. The simulated seconds of each agent's
    step (measured on this machine, 2 shared cores) have no option:
    ``camera_s`` (a render), ``perception_s`` (an encoding; None: 0.1 s for a
    ViT, 0.01 s for a self-model, 0.005 s for pixels; a batch: :meth:`perception_cost`),
    ``association_s``, ``babbling_s``, ``body_period_s`` (the control tick)
    and ``driver_period_s`` (how often the imitation is sampled).
    ``self_model``: the batch run (or model folder) whose self-model a self-model key reads.
    ``perception_batch`` N > 1: in phase 1 perception encodes the mirror's
    newest frame and up to N - 1 unseen ones in one call (:mod:`.frames`;
    phase 2 wants only the newest). ``frame_step_deg``: phase 1 offers a
    mirror frame only once some joint moved that far since the last one
    offered (None: the config's ``step_deg``, as the batch run spaces its
    frames; 0: every frame perceived).
    """

    joint_speed: float = field(
        default=45.0,
        metadata=knob(
            "--joint-speed",
            help="deg/s of the fastest joint of a movement",
            positive=True,
            minimum=MIN_JOINT_SPEED,
            maximum=MAX_JOINT_SPEED,
        ),
    )
    clock: str = field(
        default="wall", metadata=knob("--clock", help="real time (wall) or a simulated clock (sim)", choices=CLOCKS)
    )
    duration: float = field(
        default=3600.0,
        metadata=knob("--duration", help="stop after this many clock seconds at the latest", positive=True),
    )
    hold_s: float = field(
        default=2.0,
        metadata=knob("--hold", help="seconds the twin holds each test posture", positive=True, maximum=MAX_HOLD_S),
    )
    memory: str | None = field(
        default=None,
        metadata=knob("--memory", help="skip phase 1: start phase 2 from this saved memory.npz", unset="phase 1 runs"),
    )
    self_model: str | None = field(
        default=None,
        metadata=knob(
            "--self-model",
            help="with a self-model key (--preset imitate-self): the self-model a batch run trained, named by the "
            "run's folder or the model's folder (selfmodel/ in the run folder)",
            unset="the config's own from the model cache",
            metavar="DIR",
        ),
    )
    perception_batch: int = field(
        default=1,
        metadata=knob(
            "--perception-batch",
            help="phase 1: encode the newest mirror frame and up to N-1 unseen ones in one call instead of "
            "dropping them (1: the newest only)",
            minimum=1,
            maximum=MAX_PERCEPTION_BATCH,
        ),
    )
    frame_step_deg: float | None = field(
        default=None,
        metadata=knob(
            "--frame-step",
            help="phase 1: offer the memory a mirror frame only once some joint moved this many degrees since "
            "the last frame offered (0: every frame)",
            unset="the run's --step-deg, the spacing of the batch run's frames",
            minimum=0,
            maximum=MAX_FRAME_STEP_DEG,
        ),
    )
    showcase: bool = field(
        default=True,
        metadata=knob("--no-showcase", help="the twin shows only the held-out postures, not the 8 showcase ones first"),
    )
    render_process: bool = field(
        default=True,
        metadata=knob(
            "--render-in-thread",
            help="with the wall clock, render in the camera threads instead of child processes "
            "(slower: PyBullet holds the GIL)",
            inverted=True,
            option_default=True,
        ),
    )
    game: bool = field(
        default=False,
        metadata=knob(
            "--game",
            help="phase 1 is the imitation game: the robot shows postures and the person of --source imitates them",
            option_default=True,
        ),
    )
    still_threshold: float = field(
        default=2.0,
        metadata=knob(
            "--still-threshold",
            help="game: the person holds still while the mean frame difference is below this (0-255)",
            positive=True,
            maximum=MAX_STILL_THRESHOLD,
        ),
    )
    still_frames: int = field(
        default=3, metadata=knob("--still-frames", help="game: frames the person must hold still", minimum=1)
    )
    camera_s: float = field(default=0.055, metadata=knob(None, help="simulated seconds of a render", positive=True))
    perception_s: float | None = field(
        default=None, metadata=knob(None, help="simulated seconds of an encoding", positive=True)
    )
    association_s: float = field(
        default=0.002, metadata=knob(None, help="simulated seconds of an association step", positive=True)
    )
    babbling_s: float = field(
        default=0.001, metadata=knob(None, help="simulated seconds of a babbling step", positive=True)
    )
    body_period_s: float = field(default=0.02, metadata=knob(None, help="the control tick", positive=True))
    driver_period_s: float = field(
        default=0.05, metadata=knob(None, help="how often the imitation is sampled", positive=True)
    )

    def __post_init__(self) -> None:
        check_knobs(self, "live")

    def frame_step(self, step_deg: float) -> float:
        """The degrees between the mirror frames phase 1 offers, for a config babbling ``step_deg`` a frame."""
        return step_deg if self.frame_step_deg is None else self.frame_step_deg

    def perception_cost(self, encoder: ImageEncoder) -> BatchCost:
        """Simulated seconds of n images in one call (:func:`~.frames.batch_cost`; one: ``perception_s``)."""
        from mirror_imitation.apps.live.vision import batch_cost

        return batch_cost(encoder, self.perception_s or _encoding_s(encoder.name))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data."""
        return asdict(self)


def _encoding_s(name: str) -> float:
    """The simulated seconds of one encoding by the encoder ``name``: pixels 5 ms, a self-model (both arms, the
    halves cut and resized) 10 ms, a ViT 100 ms (measured on 2 shared cores)."""
    if name.startswith("pixels"):
        return 0.005
    return 0.01 if name.startswith("selfmodel") else 0.1


@dataclass(frozen=True)
class ServeOptions:
    """Where the dashboard listens and whether it stays up after the run.

    The default ``host`` 127.0.0.1 answers only requests whose Host header
    names this machine (localhost, 127.0.0.1, ::1), against DNS rebinding;
    another ``host`` is also accepted in the header (a wildcard address such
    as 0.0.0.0 accepts any name).
    """

    host: str = field(
        default="127.0.0.1",
        metadata=knob(
            "--host",
            help="address of the dashboard (on this machine's own address, only localhost Host names are answered)",
            option_default=True,
        ),
    )
    port: int = field(default=8765, metadata=knob("--port", help="port of the dashboard", option_default=True))
    stay: bool = field(
        default=True,
        metadata=knob(
            "--exit-when-done",
            help="with --serve, stop the dashboard when the run is over",
            inverted=True,
            option_default=True,
        ),
    )
