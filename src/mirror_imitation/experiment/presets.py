"""The presets: named, tested settings of the experiment, in flat field names.

Each preset is a set of flat knob names (the aliases of
:data:`mirror_imitation.experiment.config.FIELDS`) and values; explicit
options override them. ``paper`` is the paper's; ``best`` and ``best-vit``
are the best settings found on the validation postures; ``best-vit-int8`` is
``best-vit`` with the int8 ViT (its NMAE cost against fp32, +0.16 points over
3 seeds, is in ``benchmarks/results/int8_accuracy.json``); ``best-vit-block6``
is ``best-vit`` with the ViT cut after block 6; ``imitate`` imitates the
twin's actual posture (the twin takes raw held-out postures): the joint
angles themselves as values, one association per arm, babbling in 20-degree
steps towards postures of the robot's own motor repertoire, each the farthest
of 8 candidates from the goals so far (chosen on the validation split by
``studies/tune-imitate.toml``; there the tuned d = 0.02 beat the robot's own
choice of d, ``calibrate = "frames"``), and it sees through the ``motion`` focus (what
moves when the robot moves is the robot: chosen on the validation split by
``studies/focus-tune.toml``; before it, ``imitate`` fell to a constant answer
before any photo; ``--focus none`` gives the earlier preset and its numbers) with the
view undone by the still body (``align``: chosen on the validation split by
``studies/align-shift.toml``, where it turned a 5 cm view shift from 14.8% into 9.5%
and left the clean scene as it was; ``--focus motion`` gives the preset before it), and it
stores t = 400 pairs (chosen on the validation split by ``studies/imitate-t-align.toml``:
7.48% clean and 8.60% under a 5 cm shift, against 8.21% and 9.47% at t = 200, for about
twice phase 1's frames, 499 against 243; ``--t 200`` gives the preset before it), and its
key is the focused image at 48 x 48 per arm (``pixels:48``, chosen at t = 400 on the
validation split by ``studies/imitate-tune-400.toml``: 6.84% clean and 7.41% before brick,
against 7.48% and 8.35% with ``pixels:32``; ``--encoder pixels:32`` gives the preset before);
``imitate-vit`` is the earlier ``imitate`` (no focus) with the DINOv2 grid:4
features.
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
    "best-vit-block6": {**_BEST_VIT, "encoder": "dinov2-vits14:6"},
}
"""Named settings (flat field names), in the order the help lists them; explicit options override them."""
