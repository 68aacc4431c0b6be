"""The presets: named, tested settings of the experiment, in flat field names.

Each preset is a set of flat knob names (the aliases of
:data:`mirror_imitation.experiment.config.FIELDS`) and values; explicit
options override them. ``paper`` is the paper's setting; ``best`` and
``best-vit`` are the best found with raw pixels and with the DINOv2 ViT;
``best-vit-int8`` and ``best-vit-block6`` are ``best-vit`` with the int8 ViT
and with the ViT cut after block 6; ``imitate`` imitates the twin's actual
posture (joint angles as values, one association per arm, babbling that
covers the robot's repertoire, the ``align`` focus, 400 pairs, a 48 x 48 key);
``imitate-vit`` is ``imitate`` as it was before the focus (no focus, t = 200)
with the DINOv2 grid:4 features; ``imitate-self`` answers with a key the robot
learns at the mirror: a network trained on 8000 of its own focused images
(the warm-up pool in the focus, then its own joints as the answer). What each sets, the study that chose it
(searches on the validation split only) and its test numbers: docs/results.md
("The presets").

A preset's values are in the config hash of every run made from it
(``tests/data/identity.json`` records each preset's): a changed value renames
its runs and recordings, and a study that measured the old preset pins it
under ``[pinned.PRESET]``.
"""

from __future__ import annotations

from typing import Any

_PAPER: dict[str, Any] = {
    "t": 100,
    "d": "sqrt",
    "eps": 0.2,
    "rule": "dot",
    "encoder": "dinov2-vits14",
    "pooling": "cls",
}
_BEST: dict[str, Any] = {
    "t": 100,
    "d": 0.02,
    "eps": 0.12,
    "rule": "cosine",
    "encoder": "pixels:32",
    "pooling": "cls",
    "path": "latent",
}
_BEST_VIT: dict[str, Any] = {
    "t": 100,
    "d": 0.05,
    "eps": 0.2,
    "rule": "cosine",
    "encoder": "dinov2-vits14",
    "pooling": "grid:4",
}
_IMITATE: dict[str, Any] = {
    "t": 200,
    "d": 0.02,
    "eps": 0.4,
    "rule": "cosine",
    "encoder": "pixels:32",
    "pooling": "cls",
    "path": "joint",
    "step_deg": 20.0,
    "goals": "cover",
    "cover_candidates": 8,
    "posture_model": "identity",
    "per_arm": True,
    "twin_shows": "raw",
}

PRESETS: dict[str, dict[str, Any]] = {
    "paper": _PAPER,
    "best": _BEST,
    "best-vit": _BEST_VIT,
    "best-vit-int8": {**_BEST_VIT, "encoder": "dinov2-vits14-int8"},
    "imitate": {**_IMITATE, "focus": "align", "t": 400, "encoder": "pixels:48"},
    "imitate-vit": {**_IMITATE, "encoder": "dinov2-vits14", "pooling": "grid:4"},
    "imitate-self": {
        **_IMITATE,
        "t": 400,
        "focus": "align:pool=100",
        "encoder": "selfmodel:embed",
        "answer": "direct",
        "self_frames": 8000,
        "self_goals": "postures",
        "self_step_deg": 40.0,
        "self_res": 48,
        "self_epochs": 40,
    },
    "best-vit-block6": {**_BEST_VIT, "encoder": "dinov2-vits14:6"},
}
"""Named settings (flat field names), in the order the help lists them; explicit options override them."""
