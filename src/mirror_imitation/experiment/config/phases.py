"""The two phases' sections of the config: babbling at the mirror (:class:`Phase1Config`) and the twin (:class:`Phase2Config`).

Each field is defined once, with its :func:`~mirror_imitation.knobs.knob`;
each section checks itself when it is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mirror_imitation.experiment.goals import GOAL_KINDS, PATHS
from mirror_imitation.knobs import check_knobs, finite_number, knob, parse_floats3
from mirror_imitation.sim.appearance import parse_color
from mirror_imitation.sim.backdrop import background_kind
from mirror_imitation.sim.camera import check_offset
from mirror_imitation.sim.motion import check_step
from mirror_imitation.sim.scene import TWIN_BACKGROUND, TWIN_COLOR, check_scene_spec

SPLITS = ("test", "validation")
"""The splits of the babbling dataset the held-out postures may come from."""
TWIN_SHOWS = ("projected", "raw")
"""What the twin shows of a held-out posture x: G(H(x)) or x."""


@dataclass(frozen=True)
class Phase1Config:
    """Babbling at the mirror.

    ``seed`` draws the movements; ``step_deg`` is the joint step per frame;
    ``path`` moves straight in joint space or in latent space between goals
    G(z), z uniform in [-r, r]^2 with r = ``latent_range``; ``max_frames``
    caps the frames; ``mirror`` flips the view as a real mirror does;
    ``present_test`` shows the showcase postures first; ``scene`` is the
    scene at the mirror (a spec of :func:`~mirror_imitation.sim.scene.parse_scene`).
    ``goals`` says where the movements go: to G(z) for z uniform in the
    latent box (``latent``, the paper's), or to postures of the babbling
    dataset's train split (``postures``: the robot's own motor repertoire,
    disjoint from the held-out postures), or to the one of ``cover_candidates``
    such postures farthest from the goals visited so far (``cover``: the
    babbling spreads over the repertoire). ``flip`` also offers each frame's
    left-right flip paired with the mirror posture (the body is symmetric;
    see :mod:`~mirror_imitation.experiment.frames`).
    """

    seed: int = field(default=0, metadata=knob("--seed", help="babbling seed of phase 1", minimum=0))
    step_deg: float = field(
        default=3.0, metadata=knob("--step-deg", help="joint step per frame while babbling", check=check_step)
    )
    path: str = field(
        default="joint",
        metadata=knob(
            "--path", help="babbling moves in a straight line in joint space or in latent space", choices=PATHS
        ),
    )
    latent_range: float = field(
        default=1.0,
        metadata=knob(
            "--latent-range",
            help="babbling goals G(z) with z uniform in [-r, r]^2",
            positive=True,
        ),
    )
    max_frames: int = field(default=5000, metadata=knob("--max-frames", help="safety cap on phase-1 frames", minimum=1))
    mirror: bool = field(
        default=True, metadata=knob("--no-mirror", help="phase 1 sees an unflipped front view", name="mirror")
    )
    present_test: bool = field(
        default=False, metadata=knob("--present-test", help="present the showcase postures in phase 1 first")
    )
    scene: str = field(
        default="clean",
        metadata=knob("--scene", help="phase 1's scene: clean, room, outdoor, ... [:key=value,...]", metavar="SPEC"),
    )
    goals: str = field(
        default="latent",
        metadata=knob(
            "--goals",
            help="babbling goes to G(z), z in the latent box (the paper's), to postures of the dataset's train "
            "split, or (cover) to the one of --cover-candidates such postures farthest from the goals visited so far",
            choices=GOAL_KINDS,
            later=True,
        ),
    )
    flip: bool = field(
        default=False,
        metadata=knob(
            "--flip",
            help="phase 1 also offers each frame flipped left-right with the arms swapped (the body is symmetric)",
            later=True,
        ),
    )
    cover_candidates: int = field(
        default=16,
        metadata=knob("--cover-candidates", help="with --goals cover: candidates per goal", minimum=2, later=True),
    )

    def __post_init__(self) -> None:
        check_scene_spec(self.scene, "phase1.scene (--scene)")
        check_knobs(self, "phase1")


@dataclass(frozen=True)
class Phase2Config:
    """The twin: its ``color``, ``background`` and the view of it (``camera_offset``, metres), and
    the postures it shows: ``n_test`` of the babbling test split drawn with ``test_seed`` from
    ``split``, or the user's ``postures_file``; ``scene`` is the twin's scene (a spec of
    :func:`~mirror_imitation.sim.scene.parse_scene`). A ``color`` or ``background`` other than
    the default (red, white) wins over the scene's; ``camera_offset`` adds to the scene's jitter.
    ``twin_shows`` says whether the twin takes a held-out posture x as it is (``raw``) or its
    projection G(H(x)) onto the posture model (``projected``, the paper's protocol: its twin's
    postures came from the VAE's decoder)."""

    color: str = field(
        default=TWIN_COLOR,
        metadata=knob("--color", help="the twin's cover colour: red, blue, ..., '#rrggbb'", metavar="C"),
    )
    background: str = field(
        default=TWIN_BACKGROUND,
        metadata=knob("--background", help="the twin's background colour (wins over --twin-scene's)", metavar="C"),
    )
    camera_offset: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0),
        metadata=knob(
            "--camera-offset", help="shift of the view of the twin, x,y,z metres", parse=parse_floats3, metavar="X,Y,Z"
        ),
    )
    test_seed: int = field(
        default=0, metadata=knob("--test-seed", help="seed that draws the held-out postures", minimum=0)
    )
    n_test: int = field(default=100, metadata=knob("--n-test", help="number of held-out postures", minimum=1))
    split: str = field(
        default="test", metadata=knob("--split", help="draw held-out postures from test or validation", choices=SPLITS)
    )
    postures_file: str | None = field(
        default=None,
        metadata=knob(
            "--postures", help="JSON list of 10-angle postures for the twin", unset="held-out postures", metavar="FILE"
        ),
    )
    scene: str = field(
        default="clean",
        metadata=knob(
            "--twin-scene",
            help="the twin's scene, e.g. room:background=brick,light=0.6,noise=0.02",
            name="twin_scene",
            metavar="SPEC",
        ),
    )
    twin_shows: str = field(
        default="projected",
        metadata=knob(
            "--twin-shows",
            help="the twin takes a held-out posture x projected onto the posture model (G(H(x)), the paper's) or raw x",
            choices=TWIN_SHOWS,
            later=True,
        ),
    )

    def __post_init__(self) -> None:
        check_knobs(self, "phase2")
        check_scene_spec(self.scene, "phase2.scene (--twin-scene)")
        if not isinstance(self.color, str):
            raise ValueError(f"phase2.color must be a colour name, '#rrggbb' or 'r,g,b', got {self.color!r}")
        parse_color(self.color)
        if not isinstance(self.background, str):
            raise ValueError(
                f"phase2.background must be a colour, a photo name or an image file, got {self.background!r}"
            )
        background_kind(self.background)
        offset = self.camera_offset
        if isinstance(offset, (str, bytes)) or not hasattr(offset, "__len__") or len(offset) != 3:
            raise ValueError(f"phase2.camera_offset must be 3 numbers x,y,z in metres, got {offset!r}")
        numbers = [v for v in offset if finite_number(v)]
        if len(numbers) != 3:
            raise ValueError(f"phase2.camera_offset must be 3 finite numbers x,y,z in metres, got {offset!r}")
        object.__setattr__(self, "camera_offset", tuple(float(v) for v in numbers))
        check_offset(self.camera_offset, "phase2.camera_offset (--camera-offset)")
        if self.postures_file is not None and (not isinstance(self.postures_file, str) or not self.postures_file):
            raise ValueError(f"phase2.postures_file must be a file name or null, got {self.postures_file!r}")
