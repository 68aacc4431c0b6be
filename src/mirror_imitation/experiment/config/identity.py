"""Everything that names an artifact of a config: its hash, its phase-1 identity, its recordings and its cache keys.

Every other module asks here; nothing else builds such a name. The names
must stay bit for bit (a changed name orphans the key cache and the results
that carry it; ``tests/experiment/test_identity.py`` holds them for every
preset and study cell):

- :func:`config_hash`: every setting (not the package version); it names a
  run in tables and a study cell;
- :func:`phase1_dict` / :func:`phase1_json`: the sections that decide
  phase 1, saved with an interrupted run's phase 1 so ``--resume`` can tell a
  changed config; :func:`memory_identity` and :func:`saved_memory_identity`:
  what a saved memory must agree on with its config;
- :func:`stream_spec` / :func:`twin_spec`: everything that decides a
  config's phase-1 frames or its twin's keys; :func:`spec_hash` their content
  address, :func:`stream_file` / :func:`twin_file` the key cache's file names
  (a ``--postures`` file is named by the postures it holds, :func:`postures_content`);
- :func:`codec_key`, :func:`testsets_key`, :func:`twin_key`, :func:`stream_key`,
  :func:`encoder_key`: what a study worker's codecs, test sets, twin keys,
  streams and key widths are shared by.

Knobs that joined after configs were first hashed (``knob(..., later=True)``)
are left out at their defaults, as is a clean scene
(:func:`without_later_defaults`), so older configs keep their names.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from mirror_imitation import __version__
from mirror_imitation.experiment.config.files import config_to_dict
from mirror_imitation.experiment.config.sections import LATER_DEFAULTS, LATER_SECTIONS, Sectioned
from mirror_imitation.experiment.testsets import load_postures_file
from mirror_imitation.knobs import later_defaults
from mirror_imitation.perception.focus import parse_focus
from mirror_imitation.sim.backdrop import WALL_VERSION, background_kind
from mirror_imitation.sim.scene import Scene, parse_scene, twin_look

if TYPE_CHECKING:
    from mirror_imitation.core.memory import AssociativeMemory

RECORDING_FORMAT = 2
"""The version of how recorded frames are made (part of every recording's spec): 2 since the twin stands on the
mirror's white (255, not 230) and PyBullet's projection is centred on its pixels (a flip no longer moves the image
by one pixel)."""
WARMUP_DRAW = 2
"""The version of how a focus's warm-up postures are drawn (part of a focused recording's name)."""
PHASE1_SECTIONS = ("memory", "perception", "body", "phase1", "posture")
"""The sections that decide phase 1 (its memory and frames); phase 2 may change without them."""


def without_later_defaults(
    data: dict[str, Any], later: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """``to_dict`` data without the fields added later that keep their defaults, and without clean scenes.

    So a config that uses none of the later knobs keeps the hash (and the
    study recordings keep the names) it had before those knobs existed.
    ``later`` is section -> {field: default} (default :data:`LATER_DEFAULTS`).
    """
    for section, defaults in (LATER_DEFAULTS if later is None else later).items():
        if section in data:
            data[section] = {k: v for k, v in data[section].items() if defaults.get(k, object()) != v}
            if section in LATER_SECTIONS and not data[section]:
                del data[section]  # a section that joined later, at its defaults
    for section in ("phase1", "phase2"):
        if section in data and "scene" in data[section] and parse_scene(data[section]["scene"]).is_clean:
            del data[section]["scene"]
    return data


def config_hash(config: Sectioned) -> str:
    """A short hash of every setting (not the package version): names the run in tables.

    Later knobs at their defaults and a clean scene are left out, so older configs keep their hash.
    """
    data = {k: v for k, v in config_to_dict(config).items() if k != "package_version"}
    data = without_later_defaults(data, later_defaults(config.section_types()))
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


def phase1_dict(config: Sectioned) -> dict[str, Any]:
    """The sections that decide phase 1 (its memory and frames); phase 2 may change without them.

    Later knobs at their defaults and a clean scene are left out, as in :func:`config_hash`.
    """
    data = without_later_defaults(config_to_dict(config), later_defaults(config.section_types()))
    data["body"].pop("twin", None)  # the twin's body is seen in phase 2 only
    return {name: data[name] for name in (*PHASE1_SECTIONS, *LATER_SECTIONS) if name in data}


def phase1_json(config: Sectioned) -> str:
    """:func:`phase1_dict` as the text saved beside a run's phase 1."""
    return json.dumps(phase1_dict(config), sort_keys=True)


def memory_identity(config: Sectioned, key_name: str, key_dim: int) -> tuple[Any, ...]:
    """What a saved memory of ``config`` must agree on: rule, d, eps, capacity t, the keys' name and width."""
    m = config.memory
    return (m.rule, m.d, m.eps, m.t, key_name, key_dim)


def saved_memory_identity(memory: AssociativeMemory) -> tuple[Any, ...]:
    """The :func:`memory_identity` a saved memory carries."""
    return (memory.rule, memory.d, memory.eps, memory.capacity, memory.encoder, memory.key_dim)


def _section(config: Sectioned, name: str) -> dict[str, Any]:
    """A config section without the later knobs at their defaults (see :func:`without_later_defaults`)."""
    return without_later_defaults({name: config_to_dict(config)[name]})[name]


def _keys(config: Sectioned) -> dict[str, Any]:
    """How the keys are made: the encoder, its pooling, (per arm) the image halves, and the focus (unless
    ``none``: its canonical spec, which also fixes its warm-up's length, and how the warm-up is drawn)."""
    out: dict[str, Any] = {"encoder": config.perception.encoder, "pooling": config.perception.pooling}
    if config.memory.per_arm:
        out["halves"] = True
    if config.perception.focus != "none":
        out["focus"] = config.perception.focus
        out["warmup_draw"] = WARMUP_DRAW
    if _uses_selfmodel(config):
        out["selfmodel"] = selfmodel_spec(config)
    return out


def _uses_selfmodel(config: Sectioned) -> bool:
    return config.perception.encoder.split(":", 1)[0] == "selfmodel"


def selfimages_spec(config: Sectioned) -> dict[str, Any]:
    """Everything that decides a config's self-images: the learner's body, scene and view, its focus, the
    babbling (seed, goals, step, path; the posture model and the repertoire its goals come from), N and R."""
    p1, sm = config.phase1, config.selfmodel
    spec: dict[str, Any] = {
        "kind": "selfimages",
        "format": RECORDING_FORMAT,
        "package": __version__,
        "body": config.body.backend,
        "mirror": p1.mirror,
        "focus": config.perception.focus,
        "warmup_draw": WARMUP_DRAW,
        "warmup_seed": p1.seed,
        "halves": True,
        "posture": _section(config, "posture"),
        "dataset": {"dataset_seed": config.posture.dataset_seed, "dataset_n": config.posture.dataset_n},
        "seed": p1.seed if sm.seed is None else sm.seed,
        "goals": p1.goals if sm.goals is None else sm.goals,
        "step_deg": p1.step_deg if sm.step_deg is None else sm.step_deg,
        "path": p1.path,
        "latent_range": p1.latent_range,
        "cover_candidates": p1.cover_candidates,
        "frames": sm.frames,
        "resolution": sm.resolution,
    }
    scene = _scene(p1.scene)
    if scene is not None:
        spec["scene"] = scene
    return _with_eye(config, spec)


def _with_eye(config: Sectioned, spec: dict[str, Any]) -> dict[str, Any]:
    """``spec`` with the camera's sideways shift ``body.eye`` when it is not 0 (so older recordings keep their
    names)."""
    if config.body.eye:
        spec["eye"] = config.body.eye
    return spec


def selfimages_file(config: Sectioned) -> str:
    """The file name of a config's self-images in the key cache (shared by every config with the same frames)."""
    return f"selfimages-{spec_hash(selfimages_spec(config))}.npz"


def selfmodel_spec(config: Sectioned) -> dict[str, Any]:
    """What decides a config's self-model: its self-images and every network and training setting."""
    settings = {k: v for k, v in config_to_dict(config)["selfmodel"].items() if k != "answer"}
    return {"selfimages": spec_hash(selfimages_spec(config)), **settings}


def _scene(spec: str) -> dict[str, Any] | None:
    """What decides a scene's pixels, or ``None`` for the clean scene (so older recordings keep their names)."""
    scene = parse_scene(spec)
    return None if scene.is_clean else scene.fingerprint()


def stream_spec(config: Sectioned) -> dict[str, Any]:
    """Everything that decides a config's phase-1 frames (not t, d, eps, rule, max_frames).

    A scene other than the clean one is part of it.
    """
    p1 = config.phase1
    spec = {
        "kind": "stream",
        "format": RECORDING_FORMAT,
        "package": __version__,
        "body": config.body.backend,
        **_keys(config),
        "posture": _section(config, "posture") | {"dataset_seed": None, "dataset_n": None},
        "seed": p1.seed,
        "step_deg": p1.step_deg,
        "path": p1.path,
        "latent_range": p1.latent_range,
        "mirror": p1.mirror,
        "present_test": p1.present_test,
        **{k: v for k, v in _section(config, "phase1").items() if k in LATER_DEFAULTS["phase1"]},
    }
    scene = _scene(p1.scene)
    if scene is not None:
        spec["scene"] = scene
    return _with_eye(config, spec)


def postures_content(path: str) -> str:
    """What a postures file holds, by content: the SHA-256 of its postures (float64, as read), so a file
    edited in place names other recordings, and the same postures in another file the same ones."""
    return "sha256:" + hashlib.sha256(load_postures_file(path).tobytes()).hexdigest()


def _phase2(config: Sectioned) -> dict[str, Any]:
    """The phase-2 section with a postures file named by its content (:func:`postures_content`), not its path."""
    phase2 = _section(config, "phase2")
    if config.phase2.postures_file is not None:
        phase2["postures_file"] = postures_content(config.phase2.postures_file)
    return phase2


def twin_spec(config: Sectioned) -> dict[str, Any]:
    """Everything that decides the twin's keys of a config's test sets (a clean twin scene adds nothing;
    a postures file adds its content, not its path)."""
    phase2 = _phase2(config)
    scene = _scene(phase2.pop("scene", "clean"))
    if scene is not None:
        phase2["scene"] = scene
    if background_kind(config.phase2.background) == "file":
        phase2["background"] = Scene(background=config.phase2.background).fingerprint()
    seen = twin_look(parse_scene(config.phase2.scene), config.phase2.color, config.phase2.background)[1]
    if background_kind(config.phase2.background) != "color" and seen.world_backdrop:
        phase2["backdrop"] = f"world-{WALL_VERSION}"  # the photo of --background is a wall in the world
    spec = {
        "kind": "twin",
        "format": RECORDING_FORMAT,
        "package": __version__,
        "body": config.body.twin_backend,
        **_keys(config),
        "posture": _section(config, "posture"),
        "mirror": config.phase1.mirror,
        "phase2": phase2,
    }
    if config.perception.focus != "none":  # the twin's warm-up comes from the dataset's train split
        spec["dataset"] = {"dataset_seed": config.posture.dataset_seed, "dataset_n": config.posture.dataset_n}
    if parse_focus(config.perception.focus).name == "align":
        spec["aligned_to"] = spec_hash(stream_spec(config))
    return _with_eye(config, spec)


def spec_hash(spec: dict[str, Any]) -> str:
    """The content address of a recording spec."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def stream_key(config: Sectioned) -> str:
    """The content address of a config's phase-1 stream: configs that share it share their frames."""
    return spec_hash(stream_spec(config))


def twin_key(config: Sectioned) -> str:
    """The content address of a config's twin keys: configs that share it share them."""
    return spec_hash(twin_spec(config))


def stream_file(config: Sectioned) -> str:
    """The file name of a config's stream recording in the key cache."""
    return f"stream-{stream_key(config)}.npz"


def twin_file(config: Sectioned) -> str:
    """The file name of a config's twin recording in the key cache."""
    return f"twin-{twin_key(config)}.npz"


def codec_key(config: Sectioned) -> str:
    """What a config's posture codec is shared by (a study worker loads one per key)."""
    p = config.posture
    return repr((p.model, p.vae_dir, p.latent_dim, p.vae_per_arm, config.memory.per_arm))


def testsets_key(config: Sectioned) -> str:
    """What a config's test sets are shared by: the posture and phase-2 sections (a postures file by its
    content) and the mirror."""
    data = config_to_dict(config)
    if config.phase2.postures_file is not None:
        data["phase2"]["postures_file"] = postures_content(config.phase2.postures_file)
    return repr((data["posture"], data["phase2"], config.phase1.mirror))


def encoder_key(config: Sectioned) -> tuple[object, ...]:
    """What the width of a config's keys is shared by: the encoder, its pooling and the per-arm halves
    (and a self-model's embedding width)."""
    key: tuple[object, ...] = (config.perception.encoder, config.perception.pooling, config.memory.per_arm)
    return (*key, config.selfmodel.embed) if _uses_selfmodel(config) else key
